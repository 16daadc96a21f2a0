"""The two ways to a daemon: iceoryx2 on its host, Zenoh through a
piezod-bridge. Both give the same three things: the latest status, the
telemetry batches as they come, and a command's reply."""

import ctypes
import os
import tempfile
import time
from typing import Iterator, Optional

from . import messages as m

POLL_S = 0.0005


class TransportError(Exception):
    """The daemon (or its bridge) cannot be reached."""


def runtime_dir() -> str:
    """piezod's runtime directory, found as daemon/protocol/src/runtime.rs does."""
    if "PIEZOD_RUNTIME_DIR" in os.environ:
        return os.environ["PIEZOD_RUNTIME_DIR"]
    if os.path.isdir("/run/piezod"):
        return "/run/piezod"
    if "XDG_RUNTIME_DIR" in os.environ:
        return os.path.join(os.environ["XDG_RUNTIME_DIR"], "piezod")
    return os.path.join(tempfile.gettempdir(), f"piezod-{os.getuid()}")


def _ended_pid(path: str):
    """The pid in `path` if that process is gone; None if it lives or the file says nothing."""
    try:
        with open(path) as f:
            pid = int(f.read().strip())
        if pid <= 0:
            return None
    except (OSError, ValueError):
        return None
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return pid
    except PermissionError:
        return None
    return None


def _received(subscriber, cls):
    """What `subscriber` receives, copied as `cls`, forever; `None` when
    there was nothing for a moment."""
    while True:
        s = subscriber.receive()
        if s is None:
            time.sleep(POLL_S)
            yield None
        else:
            yield cls.from_buffer_copy(s.payload().contents)


class Iceoryx2:
    """On the daemon's host: its own iceoryx2 root and this run's prefix."""

    def __init__(self, instance: str):
        import iceoryx2 as iox2

        self._iox2 = iox2
        directory = runtime_dir()
        # The pid first, as daemon/protocol/src/runtime.rs reads it: a killed
        # run's prefix must not be used (its files would outlive the sweep).
        ended = _ended_pid(os.path.join(directory, f"{instance}.pid"))
        if ended is not None:
            raise TransportError(
                f"no piezod instance '{instance}' is running (its last run, pid {ended}, ended without stopping; "
                "the next start cleans up)"
            )
        try:
            with open(os.path.join(directory, f"{instance}.prefix")) as f:
                prefix = f.read().strip()
        except FileNotFoundError:
            raise TransportError(f"no piezod instance '{instance}' is running (nothing in {directory})") from None
        except PermissionError:
            raise TransportError(f"permission denied: {directory} is the piezod group's (deploy/SECURITY.md)") from None
        self._directory, self._instance = directory, instance
        config = iox2.config.default()
        config.global_cfg.root_path = iox2.Path.new(os.path.join(directory, "iox2") + "/")
        config.global_cfg.prefix = iox2.FileName.new(prefix)
        iox2.set_log_level_from_env_or(iox2.LogLevel.Warn)
        self._node = iox2.NodeBuilder.new().config(config).create(iox2.ServiceType.Ipc)

        def service(what):
            return iox2.ServiceName.new(f"piezod/{instance}/{what}")

        self._service = service
        self._record = None
        try:
            self._telemetry = (
                self._node.service_builder(service("telemetry"))
                .publish_subscribe(m.TelemetryBatch)
                .open()
                .subscriber_builder()
                .create()
            )
            self._status = (
                self._node.service_builder(service("status")).publish_subscribe(m.Status).open().subscriber_builder().create()
            )
            commands = self._node.service_builder(service("command")).request_response(m.Command, m.CommandReply).open()
            self._client = commands.client_builder().create()
        except Exception as e:  # iceoryx2 raises its own types
            raise TransportError(f"piezod instance '{instance}': {e}") from e

    def status(self, timeout: float) -> m.Status:
        deadline = time.monotonic() + timeout
        latest = None
        while latest is None and time.monotonic() < deadline:
            while True:
                s = self._status.receive()
                if s is None:
                    break
                latest = m.Status.from_buffer_copy(s.payload().contents)
            if latest is None:
                time.sleep(0.001)
        if latest is None:
            raise TransportError(f"no status within {timeout} s")
        return latest

    def batches(self) -> Iterator[Optional[m.TelemetryBatch]]:
        """Every batch from now on, as it comes; `None` when there was none
        for a moment. What waited in the buffer since the last stream is
        dropped first: a stream is fresh data, never seconds-old rows."""
        while self._telemetry.receive() is not None:
            pass
        yield from _received(self._telemetry, m.TelemetryBatch)

    def record_batches(self) -> Iterator[Optional[m.RecordBatch]]:
        """The data recorder's batches (every session's), as they come;
        `None` when there was none for a moment. Subscribed at the first
        call: subscribe before starting a recording."""
        if self._record is None:
            self._record = (
                self._node.service_builder(self._service("record"))
                .publish_subscribe(m.RecordBatch)
                .open()
                .subscriber_builder()
                .create()
            )
        yield from _received(self._record, m.RecordBatch)

    def run(self, timeout: float) -> dict:
        """What the running instance says of itself (build, profile, design),
        from the file it writes beside its prefix (daemon/protocol/src/runtime.rs)."""
        import json

        path = os.path.join(self._directory, f"{self._instance}.run.json")
        try:
            with open(os.path.join(self._directory, f"{self._instance}.pid")) as f:
                pid = int(f.read().strip())
            with open(path) as f:
                run = json.load(f)
        except (OSError, ValueError) as e:
            raise TransportError(f"{path}: {e}") from e
        if run.get("pid") != pid:
            raise TransportError(f"{path} describes run {run.get('pid')}, not the running {pid}")
        return run

    def request(self, command: m.Command, timeout: float) -> m.CommandReply:
        pending = self._client.send_copy(command)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            r = pending.receive()
            if r is not None:
                return m.CommandReply.from_buffer_copy(r.payload().contents)
            time.sleep(0.001)
        raise TransportError(f"no answer within {timeout} s")

    def close(self) -> None:
        self._telemetry = self._status = self._client = self._record = self._node = None


class Zenoh:
    """From anywhere: the keys piezod-bridge serves (protocol/src/remote.rs)."""

    def __init__(self, instance: str, endpoint: Optional[str], host: Optional[str] = None, config_file: Optional[str] = None):
        import json

        import zenoh

        self._zenoh = zenoh
        config = zenoh.Config.from_file(config_file) if config_file else zenoh.Config()
        if endpoint:
            config.insert_json5("connect/endpoints", json.dumps([endpoint]))
        config.insert_json5("scouting/multicast/enabled", "false")
        # A client of the bridges named, never a peer: a peer also connects
        # to every peer a bridge tells it of, and a stopped one held later
        # sessions up (as in piezoctl's client/remote.rs).
        config.insert_json5("mode", '"client"')
        user = json.loads(config.get_json("transport/auth/usrpwd/user"))
        try:
            self._session = zenoh.open(config)
        except zenoh.ZError as e:  # a client whose bridge is not reachable
            raise TransportError(f"zenoh: {e}") from e
        base = f"piezod/{host or '*'}/{instance}"
        self._keys = {w: f"{base}/{w}" for w in ("telemetry", "record", "status", "command", "sync", "run")}
        if user:
            # An authenticating bridge learns the sender from the key (its
            # access rules let this user query only its own).
            self._keys["command"] += f"/{user}"
        self._instance = instance

    def _decode(self, sample, cls):
        expected = f"application/octet-stream;{cls.type_name()}"
        if str(sample.encoding) != expected:
            raise TransportError(f"payload encoded as {sample.encoding}, expected {expected}")
        data = sample.payload.to_bytes()
        if len(data) != ctypes.sizeof(cls):
            raise TransportError(f"{len(data)} bytes for a {cls.__name__}")
        return cls.from_buffer_copy(data)

    def status(self, timeout: float) -> m.Status:
        sub = self._session.declare_subscriber(self._keys["status"], self._zenoh.handlers.FifoChannel(16))
        try:
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline:
                s = sub.try_recv()
                if s is not None:
                    return self._decode(s, m.Status)
                time.sleep(0.005)
        finally:
            sub.undeclare()
        raise TransportError(f"no status of '{self._instance}' within {timeout} s: is its bridge reachable?")

    def _sync(self, sub, timeout: float = 5.0) -> None:
        """Waits until every bridge serving the instance has answered the
        sync query, then drops what `sub` got before: batches after the
        answer have no gap the bridge did not see (a new subscription is
        not routed at once; protocol/src/remote.rs, SYNC)."""
        replies = list(self._session.get(self._keys["sync"], timeout=timeout))
        if not any(r.ok is not None for r in replies):
            raise TransportError(f"no bridge serving '{self._instance}' answered within {timeout} s")
        while sub.try_recv() is not None:
            pass

    def _stream(self, what: str, cls):
        # Subscribed only while a stream reads: a subscription nobody reads
        # would fill its channel, and a full channel stalls this session's
        # receiving (status and replies too). Yields `None` once subscribed
        # and synced, then every batch, `None` when there was none for a moment.
        sub = self._session.declare_subscriber(self._keys[what], self._zenoh.handlers.FifoChannel(1024))
        try:
            self._sync(sub)
            while True:
                s = sub.try_recv()
                if s is None:
                    time.sleep(POLL_S)
                    yield None
                else:
                    yield self._decode(s, cls)
        finally:
            sub.undeclare()

    def batches(self) -> Iterator[Optional[m.TelemetryBatch]]:
        yield from self._stream("telemetry", m.TelemetryBatch)

    def record_batches(self) -> Iterator[Optional[m.RecordBatch]]:
        """The data recorder's batches through the bridge (it relays them
        while a recording it forwarded has a subscriber)."""
        yield from self._stream("record", m.RecordBatch)

    def run(self, timeout: float) -> dict:
        """What the running instance says of itself, from its bridge (protocol/src/remote.rs, RUN)."""
        import json

        for r in self._session.get(self._keys["run"], timeout=timeout):
            if r.ok is not None:
                return json.loads(r.ok.payload.to_bytes())
        raise TransportError(f"no bridge serving '{self._instance}' described its run within {timeout} s")

    def request(self, command: m.Command, timeout: float) -> m.CommandReply:
        replies = list(self._session.get(self._keys["command"], payload=bytes(command), timeout=timeout))
        answers = [r.ok for r in replies if r.ok is not None]
        if not answers:
            errors = [str(r.err.payload.to_string()) for r in replies if r.err is not None]
            raise TransportError(f"no bridge serving '{self._instance}' answered {errors or ''}".strip())
        if len(answers) > 1:
            raise TransportError(f"'{self._instance}' answered from several hosts: pass host=")
        return self._decode(answers[0], m.CommandReply)

    def close(self) -> None:
        self._session.close()
