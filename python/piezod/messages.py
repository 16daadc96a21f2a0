"""The payloads of daemon/protocol/src/messages.rs as ctypes structures,
field for field (layout version 3), and the wire constants.

`type_name()` returns the Rust `#[type_name]`: iceoryx2 refuses a mismatch,
and over Zenoh it is the encoding's schema. `cargo test -p protocol --test
python_mirrors` loads this file and compares every size and offset with
the Rust side. Only ctypes here: the layout test needs nothing installed.
"""

import ctypes

VERSION = 3
BATCH_SAMPLES = 64
TEXT_BYTES = 128
COMMAND_DATA = 4096
RECORD_SIGNALS = 32
RECORD_ROWS = 64

# TelemetrySample.flags
FLAG_RC_ACTIVE = 1
FLAG_RC_TRIPPED = 2
FLAG_DELAY_CLAMPED = 4
FLAG_LEARNING_STAGED = 8
FLAG_IIC_IDENTIFYING = 16
FLAG_IIC_MEASURING = 32
FLAG_IIC_LEARNING_OFF = 64
FLAG_AT_TRAVEL_LIMIT = 128
FLAG_OUTPUT_SATURATED = 256
FLAG_INPUTS_HELD = 512
FLAG_ON_TARGET_X = 1024
FLAG_ON_TARGET_Y = 2048
FLAG_ON_TARGET_Z = 4096

# TelemetrySample.lines: a raster wave's scan clocks
LINE_PIXEL_CLOCK = 1
LINE_LINE_CLOCK = 2
LINE_FRAME_CLOCK = 4

# Command.kind
CMD = {
    "feedback-gain": 1,
    "repetitive": 2,
    "delay-range": 3,
    "velocity": 4,
    "clear-fault": 5,
    "q-filter": 6,
    "learning-filter": 7,
    "iic-learning": 8,
    "iic-reset": 9,
    "iic-rho": 10,
    "iic-phi": 11,
    "triangle": 12,
    "trial": 13,
    "setpoint": 14,
    "blackbox-save": 15,
    "record-start": 16,
    "record-stop": 17,
    "record-trigger": 18,
    "on-target": 19,
    "wave-load": 20,
    "wave-start": 21,
    "wave-stop": 22,
    "wave-show": 23,
    "trigger-distance": 24,
    "trigger-band": 25,
    "trigger-on-target": 26,
}

# The data recorder's signals, in their wire order: a signal's id is
# index × 4 + axis (x 0, y 1, z 2); the loop's are on x
# (daemon/protocol/src/signals.rs).
SIGNALS = [
    "r_nm", "y_nm", "e_nm", "u_v", "ff_v", "cap_nm", "u_hz", "w_nm", "n_samples", "alpha_rad",
    "v1_v", "v2_v", "v3_v", "v4_v", "trial", "state", "flags", "fault", "wake_us", "exec_us",
    "on_target", "lines",
]
LOOP_SIGNALS = {"trial", "state", "flags", "fault", "wake_us", "exec_us", "lines"}
WALKING_SIGNALS = {"cap_nm", "u_hz", "w_nm", "n_samples", "alpha_rad", "v1_v", "v2_v", "v3_v", "v4_v"}
# record-start's trigger kinds (args[0]); a threshold's edge (args[2]).
TRIGGER_KINDS = {"immediate": 0, "command": 1, "threshold": 2, "fault": 3, "trial": 4}
EDGES = {">": 0, "<": 1, "<>": 2}
# RecordBatch.trigger_k before the trigger.
NOT_TRIGGERED = 2**64 - 1

# CommandReply.code
REJECT = {
    1: "version",
    2: "unknown",
    3: "not finite",
    4: "out of range",
    5: "unstable",
    6: "criterion",
    7: "not applicable",
    8: "busy",
    9: "length",
    10: "denied",
}

STATE = {0: "unconfigured", 1: "inactive", 2: "active", 3: "fault", 4: "stopping"}
LEARNER_STATE = {0: "identifying", 1: "learning", 2: "off", 3: "halted", 4: "stalled", 5: "waiting"}
AXIS = {"x": 0, "y": 1, "z": 2}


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
        ("lines", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
        ("feedforward_v", ctypes.c_double),
        ("trial", ctypes.c_uint64),
        ("more_axes", AxisSample * 2),
    ]

    @staticmethod
    def type_name() -> str:
        return "piezod::TelemetrySample::v4"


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
        return "piezod::TelemetryBatch::v4"


class Status(ctypes.Structure):
    _fields_ = [
        ("version", ctypes.c_uint32),
        ("state", ctypes.c_uint32),
        ("sequence", ctypes.c_uint64),
        ("cycles", ctypes.c_uint64),
        ("overruns", ctypes.c_uint64),
        ("telemetry_dropped", ctypes.c_uint64),
        ("telemetry_batches", ctypes.c_uint64),
        ("subscribers", ctypes.c_uint64),
        ("subscriber_lost_batches", ctypes.c_uint64),
        ("rms_error_nm", ctypes.c_double),
        ("delay_min", ctypes.c_uint32),
        ("delay_max", ctypes.c_uint32),
        ("wake_p99_us", ctypes.c_double),
        ("wake_max_us", ctypes.c_double),
        ("exec_max_us", ctypes.c_double),
        ("iic_state", ctypes.c_uint32),
        ("axes", ctypes.c_uint32),
        ("stage", ctypes.c_uint32),
        ("on_target", ctypes.c_uint32),
        ("iic_iteration", ctypes.c_uint64),
        ("iic_trial_rms_nm", ctypes.c_double),
        ("iic_trial_samples", ctypes.c_uint64),
        ("more_axes_iic_state", ctypes.c_uint32 * 2),
        ("more_axes_trial_rms_nm", ctypes.c_double * 2),
        ("fault", ctypes.c_uint8 * TEXT_BYTES),
    ]

    @staticmethod
    def type_name() -> str:
        return "piezod::Status::v3"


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
        ("value", ctypes.c_uint32),
        ("text", ctypes.c_uint8 * TEXT_BYTES),
    ]

    @staticmethod
    def type_name() -> str:
        return "piezod::CommandReply::v3"


class RecordBatch(ctypes.Structure):
    _fields_ = [
        ("version", ctypes.c_uint32),
        ("session", ctypes.c_uint32),
        ("sequence", ctypes.c_uint64),
        ("count", ctypes.c_uint32),
        ("signals", ctypes.c_uint32),
        ("dropped_before", ctypes.c_uint64),
        ("trigger_k", ctypes.c_uint64),
        ("ended", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
        ("realtime_ns", ctypes.c_int64),
        ("monotonic_ns", ctypes.c_int64),
        ("period_ns", ctypes.c_int64),
        ("k", ctypes.c_uint64 * RECORD_ROWS),
        ("t_ns", ctypes.c_int64 * RECORD_ROWS),
        ("values", (ctypes.c_double * RECORD_SIGNALS) * RECORD_ROWS),
    ]

    @staticmethod
    def type_name() -> str:
        return "piezod::RecordBatch::v3"


MESSAGES = [AxisSample, TelemetrySample, TelemetryBatch, Status, Command, CommandReply, RecordBatch]


def text(field) -> str:
    """The text of a NUL-padded byte field."""
    return bytes(field).split(b"\0", 1)[0].decode("utf-8", "replace")


def command(kind: str, args=(), data=(), axis: str = "x") -> Command:
    """A command of `kind` (a key of CMD) with up to four scalar arguments
    and an array, addressed to `axis` (what each argument means:
    daemon/protocol/src/request.rs)."""
    c = Command(version=VERSION, kind=CMD[kind], axis=AXIS[axis])
    if len(args) > 4 or len(data) > COMMAND_DATA:
        raise ValueError(f"{kind}: at most 4 arguments and {COMMAND_DATA} data values")
    for i, a in enumerate(args):
        c.args[i] = float(a)
    for i, v in enumerate(data):
        c.data[i] = float(v)
    c.len = len(data)
    return c
