"""Watch and steer a running piezod from Python over iceoryx2.

    python piezod_client.py --instance walking-piezo --seconds 3 --velocity-um-s 12

Subscribes to the daemon's telemetry, prints the rms tracking error and
the sample count, then asks the daemon to change the ramp velocity and
prints its answer. Exits non-zero when no telemetry arrived, a sequence
gap was seen, or the request was not answered.

Shared memory is created by the daemon for its own user (mode 0600): run
this as the same user as piezod (or see deploy/piezod.service for sharing).
The structures below mirror daemon/protocol/src/messages.rs field by field;
`type_name()` must return the same string as the Rust `#[type_name]`.
"""

import argparse
import ctypes
import math
import os
import sys
import tempfile
import time

import iceoryx2 as iox2

TEXT_BYTES = 128
BATCH_SAMPLES = 64
VERSION = 3
COMMAND_DATA = 4096
CMD_VELOCITY = 4


class AxisSample(ctypes.Structure):
    _fields_ = [
        ("r_nm", ctypes.c_double),
        ("y_nm", ctypes.c_double),
        ("e_nm", ctypes.c_double),
        ("feedforward_v", ctypes.c_double),
    ]

    @staticmethod
    def type_name() -> str:
        return "piezod::AxisSample::v3"


class TelemetrySample(ctypes.Structure):
    _fields_ = [
        ("k", ctypes.c_uint64),
        ("t_ns", ctypes.c_int64),
        ("r_nm", ctypes.c_double),
        ("y_nm", ctypes.c_double),
        ("e_nm", ctypes.c_double),
        ("w_nm", ctypes.c_double),
        ("u_hz", ctypes.c_double),
        ("alpha_rad", ctypes.c_double),
        ("capacitive_nm", ctypes.c_double),
        ("volts", ctypes.c_double * 4),
        ("delay_samples", ctypes.c_uint32),
        ("flags", ctypes.c_uint32),
        ("feedforward_v", ctypes.c_double),
        ("trial", ctypes.c_uint64),
        ("more_axes", AxisSample * 2),
    ]

    @staticmethod
    def type_name() -> str:
        return "piezod::TelemetrySample::v3"


class TelemetryBatch(ctypes.Structure):
    _fields_ = [
        ("version", ctypes.c_uint32),
        ("count", ctypes.c_uint32),
        ("sequence", ctypes.c_uint64),
        ("dropped_before", ctypes.c_uint64),
        ("realtime_ns", ctypes.c_int64),
        ("samples", TelemetrySample * BATCH_SAMPLES),
    ]

    @staticmethod
    def type_name() -> str:
        return "piezod::TelemetryBatch::v3"


class Command(ctypes.Structure):
    _fields_ = [
        ("version", ctypes.c_uint32),
        ("kind", ctypes.c_uint32),
        ("len", ctypes.c_uint32),
        ("axis", ctypes.c_uint32),
        ("args", ctypes.c_double * 4),
        ("data", ctypes.c_double * COMMAND_DATA),
    ]

    @staticmethod
    def type_name() -> str:
        return "piezod::Command::v3"


class CommandReply(ctypes.Structure):
    _fields_ = [
        ("version", ctypes.c_uint32),
        ("accepted", ctypes.c_uint32),
        ("code", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
        ("text", ctypes.c_uint8 * TEXT_BYTES),
    ]

    @staticmethod
    def type_name() -> str:
        return "piezod::CommandReply::v3"


def service(instance: str, what: str) -> "iox2.ServiceName":
    return iox2.ServiceName.new(f"piezod/{instance}/{what}")


def runtime_dir() -> str:
    """piezod's runtime directory, found as daemon/protocol/src/runtime.rs does."""
    if "PIEZOD_RUNTIME_DIR" in os.environ:
        return os.environ["PIEZOD_RUNTIME_DIR"]
    if os.path.isdir("/run/piezod"):
        return "/run/piezod"
    if "XDG_RUNTIME_DIR" in os.environ:
        return os.path.join(os.environ["XDG_RUNTIME_DIR"], "piezod")
    return os.path.join(tempfile.gettempdir(), f"piezod-{os.getuid()}")


def config_for(instance: str) -> "iox2.config.Config":
    """The iceoryx2 configuration of the running instance: its root and prefix."""
    directory = runtime_dir()
    try:
        with open(os.path.join(directory, f"{instance}.prefix")) as f:
            prefix = f.read().strip()
    except FileNotFoundError:
        sys.exit(f"no piezod instance '{instance}' is running (nothing in {directory})")
    except PermissionError:
        sys.exit(f"permission denied: {directory} is the piezod group's (see deploy/SECURITY.md)")
    config = iox2.config.default()
    config.global_cfg.root_path = iox2.Path.new(os.path.join(directory, "iox2") + "/")
    config.global_cfg.prefix = iox2.FileName.new(prefix)
    return config


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--instance", default="walking-piezo")
    p.add_argument("--seconds", type=float, default=3.0)
    p.add_argument("--velocity-um-s", type=float, default=12.0)
    a = p.parse_args()

    iox2.set_log_level_from_env_or(iox2.LogLevel.Warn)
    node = iox2.NodeBuilder.new().config(config_for(a.instance)).create(iox2.ServiceType.Ipc)

    telemetry = node.service_builder(service(a.instance, "telemetry")).publish_subscribe(TelemetryBatch).open()
    subscriber = telemetry.subscriber_builder().create()
    samples, sum_e2, gaps, next_seq = 0, 0.0, 0, None
    end = time.monotonic() + a.seconds
    while time.monotonic() < end:
        while True:
            sample = subscriber.receive()
            if sample is None:
                break
            batch = sample.payload().contents
            if next_seq is not None and batch.sequence != next_seq:
                gaps += batch.sequence - next_seq
            next_seq = batch.sequence + 1
            for s in batch.samples[: batch.count]:
                sum_e2 += s.e_nm * s.e_nm
                samples += 1
        node.wait(iox2.Duration.from_millis(1))
    rms = math.sqrt(sum_e2 / samples) if samples else float("nan")
    print(f"telemetry: {samples} samples, rms error {rms:.2f} nm, {gaps} batches missed")

    commands = node.service_builder(service(a.instance, "command")).request_response(Command, CommandReply).open()
    client = commands.client_builder().create()
    request = Command(version=VERSION, kind=CMD_VELOCITY)
    request.args[0] = a.velocity_um_s
    pending = client.send_copy(request)
    reply = None
    deadline = time.monotonic() + 5.0
    while reply is None and time.monotonic() < deadline:
        response = pending.receive()
        if response is not None:
            r = response.payload().contents
            reply = (bool(r.accepted), r.code, bytes(r.text).split(b"\0", 1)[0].decode())
        else:
            node.wait(iox2.Duration.from_millis(1))
    print(f"set velocity {a.velocity_um_s} µm/s: {reply}")

    ok = samples > 0 and gaps == 0 and reply is not None and reply[0]
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
