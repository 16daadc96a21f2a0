"""Watch and steer a running piezod from Python.

    import piezod
    stage = piezod.connect("walking-piezo")                          # iceoryx2, on its host
    stage = piezod.connect("walking-piezo", transport="zenoh",
                           endpoint="tcp/10.0.0.2:7447")             # through piezod-bridge
    rows = stage.telemetry(2.0)                                       # numpy structured array
    rec = piezod.read_mcap("run.mcap")                                # a data-recorder file
    stage.set_velocity(12.0)                                          # raises piezod.Rejected

The setters mirror `piezoctl set`; the daemon validates every request and
answers with a code and a reason, which a refusal raises as `Rejected`.
"""

import os
import time
from dataclasses import dataclass
from typing import Dict, Iterator, Optional, Sequence

import numpy as np

from . import blackbox, messages, recording, transports, waves
from .messages import REJECT, STATE, LEARNER_STATE, TelemetrySample
from .recording import McapRecording, read_mcap
from .transports import TransportError

__all__ = [
    "connect", "Client", "Batch", "Rejected", "TransportError", "SAMPLE_DTYPE", "blackbox", "messages",
    "McapRecording", "read_mcap", "waves",
]

#: One telemetry sample as a numpy record: the fields of the C header's
#: `piezod_telemetry_sample`, `volts` a (4,) array, `more_axes` (y, z) a
#: (2,) array of records with `r_nm`, `y_nm`, `e_nm`, `feedforward_v`.
SAMPLE_DTYPE = np.dtype(TelemetrySample)


class Rejected(Exception):
    """The daemon refused a request: its code (see `messages.REJECT`) and reason.
    The loop runs on, unchanged."""

    def __init__(self, code: int, reason: str):
        self.code = code
        self.name = REJECT.get(code, "unknown")
        self.reason = reason
        super().__init__(f"rejected ({self.name}, code {code}): {reason}")


@dataclass
class Batch:
    """Consecutive samples as they arrived, and what went missing before them."""

    samples: np.ndarray
    sequence: int
    #: Batches missing since the previous one (lost on the way).
    sequence_gap: int
    #: Samples missing since the previous batch, by cycle index.
    lost_samples: int
    #: Samples the daemon's RT ring could not hand over, since its start.
    dropped_before: int


def _rows(batch: messages.TelemetryBatch) -> np.ndarray:
    n = min(batch.count, messages.BATCH_SAMPLES)
    return np.frombuffer(bytes(batch.samples), dtype=SAMPLE_DTYPE, count=n).copy()


class Client:
    """One daemon instance over one transport (`connect` makes it)."""

    def __init__(self, transport):
        self._t = transport

    def close(self) -> None:
        self._t.close()

    def __enter__(self) -> "Client":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def status(self, timeout: float = 3.0) -> Dict[str, object]:
        """The daemon's latest status, with the state names spelled out."""
        s = self._t.status(timeout)
        out = {name: getattr(s, name) for name, _ in messages.Status._fields_}
        for name in ("more_axes_iic_state", "more_axes_trial_rms_nm"):
            out[name] = list(out[name])
        out["fault"] = messages.text(s.fault)
        out["state_name"] = STATE.get(s.state, "?")
        out["iic_state_name"] = LEARNER_STATE.get(s.iic_state, "?")
        return out

    def run(self, timeout: float = 3.0) -> Dict[str, object]:
        """What the running daemon says of itself: instance, host, build,
        backend, sample rate, axes, its design, and `profile` (`toml`: the
        profile as it runs, every default filled in)."""
        return self._t.run(timeout)

    def stream(self, timeout: float = 5.0) -> Iterator[Batch]:
        """Batches as they come, with gap accounting; stops after `timeout`
        seconds without one."""
        next_seq: Optional[int] = None
        next_k: Optional[int] = None
        last = time.monotonic()
        for b in self._t.batches():
            if b is None:
                if time.monotonic() - last > timeout:
                    return
                continue
            last = time.monotonic()
            rows = _rows(b)
            gap = 0 if next_seq is None else max(0, b.sequence - next_seq)
            lost = 0 if next_k is None or len(rows) == 0 else max(0, int(rows["k"][0]) - next_k)
            next_seq = b.sequence + 1
            if len(rows):
                next_k = int(rows["k"][-1]) + 1
            yield Batch(rows, b.sequence, gap, lost, b.dropped_before)

    def telemetry(self, seconds: float) -> np.ndarray:
        """`seconds` of telemetry from now: one row per sample (`SAMPLE_DTYPE`)."""
        parts = []
        end = time.monotonic() + seconds
        for batch in self.stream():
            parts.append(batch.samples)
            if time.monotonic() >= end:
                break
        return np.concatenate(parts) if parts else np.zeros(0, dtype=SAMPLE_DTYPE)

    # Requests: the arguments as daemon/protocol/src/request.rs lays them out.

    def _send(self, kind: str, args: Sequence[float] = (), data: Sequence[float] = (), axis: str = "x") -> str:
        reply = self._t.request(messages.command(kind, args, data, axis), 5.0)
        reason = messages.text(reply.text)
        if reply.accepted != 1:
            raise Rejected(reply.code, reason)
        return reason

    def set_feedback_gain(self, k: float, f_zc_hz: float = 5.0, axis: str = "x") -> str:
        """Walking piezo: the PI's k and zero; nanopositioner: C_fb's gain."""
        return self._send("feedback-gain", (k, f_zc_hz), axis=axis)

    def set_rc(self, on: bool) -> str:
        return self._send("repetitive", (1.0 if on else 0.0,))

    def set_delay_range(self, m_samples: int, big_m_samples: int) -> str:
        return self._send("delay-range", (m_samples, big_m_samples))

    def set_velocity(self, um_s: float) -> str:
        return self._send("velocity", (um_s,))

    def set_q_filter(self, taps: Sequence[float]) -> str:
        return self._send("q-filter", data=taps)

    def set_learning_filter(self, num: Sequence[float], den: Sequence[float], preview_samples: int) -> str:
        return self._send("learning-filter", (len(num), preview_samples), list(num) + list(den))

    def set_setpoint(self, nm: float, speed_um_s: float = 0.0, axis: str = "x") -> str:
        """Walking piezo: move there (0: the current speed) and hold; nanopositioner: the centre."""
        return self._send("setpoint", (nm, speed_um_s), axis=axis)

    def set_triangle(self, amplitude_nm: float, frequency_hz: float = 0.0, axis: str = "x") -> str:
        return self._send("triangle", (amplitude_nm, frequency_hz), axis=axis)

    def set_trial(self, periods: int, axis: str = "x") -> str:
        return self._send("trial", (periods,), axis=axis)

    def set_iic_learning(self, on: bool, axis: str = "x") -> str:
        return self._send("iic-learning", (1.0 if on else 0.0,), axis=axis)

    def iic_reset(self, axis: str = "x") -> str:
        return self._send("iic-reset", axis=axis)

    def set_iic_rho(self, rho: Sequence[float], axis: str = "x") -> str:
        return self._send("iic-rho", data=rho, axis=axis)

    def set_iic_phi(self, phi: Sequence[float], axis: str = "x") -> str:
        return self._send("iic-phi", data=phi, axis=axis)

    def load_wave(self, wave) -> str:
        """Loads a wave table (a file's path, or the same as a dict:
        `piezod.waves`) into the daemon, which checks it; not playing yet.
        The daemon's answer, or `Rejected` naming what failed."""
        if isinstance(wave, (str, os.PathLike)):
            wave = waves.read(wave)
        numbers = waves.encode(wave)
        n = messages.COMMAND_DATA
        parts = [numbers[i:i + n] for i in range(0, len(numbers), n)]
        token = int.from_bytes(os.urandom(4), "little")
        reason = ""
        for i, part in enumerate(parts):
            reason = self._send("wave-load", (i, len(parts), token), part)
        return reason

    def start_wave(self) -> str:
        """Plays the loaded wave from the next trial boundary (the IIC learns it)."""
        return self._send("wave-start")

    def stop_wave(self) -> str:
        """Stops it at the end of its period: the stage holds where it starts."""
        return self._send("wave-stop")

    def show_wave(self) -> str:
        """What wave is loaded, and whether it plays."""
        return self._send("wave-show")

    def set_trigger_distance(self, line: int, start_nm: float, step_nm: float, stop_nm: float, *,
                             measured: bool = False, rising: bool = True, width_s: float = 50e-6,
                             axis: str = "x") -> str:
        """A position-distance trigger on digital line `line` (3 to 7): a
        pulse of `width_s` each time the axis's reference (or measured
        position) passes the next of start, start + step, … up to stop."""
        data = (line, 1.0 if measured else 0.0, 1.0 if rising else 0.0)
        return self._send("trigger-distance", (start_nm, step_nm, stop_nm, width_s), data, axis=axis)

    def set_trigger_band(self, line: int, min_nm: float, max_nm: float, *, measured: bool = True,
                         inside: bool = True, axis: str = "x") -> str:
        """Digital line `line` (3 to 7) high while the axis's measured
        position (or, `measured=False`, its reference) lies inside
        [min_nm, max_nm] (or, `inside=False`, outside it)."""
        data = (line, 1.0 if measured else 0.0, 1.0 if inside else 0.0)
        return self._send("trigger-band", (min_nm, max_nm), data, axis=axis)

    def set_trigger_on_target(self, line: int, axis: str = "x") -> str:
        """Digital line `line` (3 to 7) high while the axis is on target (its
        window and settling time, as `set_on_target` sets them)."""
        return self._send("trigger-on-target", (), (line,), axis=axis)

    def set_trigger_off(self, line: int) -> str:
        """Line `line`'s trigger (of any kind) off."""
        return self._send("trigger-distance", (), (line,))

    def set_on_target(self, window_nm: float, settle_s: float, axis: str = "x") -> str:
        """The axis's on-target window and settling time (`status()["on_target"]`
        bit i: axis i on target; telemetry flags `messages.FLAG_ON_TARGET_X << i`)."""
        return self._send("on-target", [window_nm, settle_s], axis=axis)

    def clear_fault(self) -> str:
        return self._send("clear-fault")

    # The data recorder (either transport; `piezoctl record --signals`
    # streams to a file, this keeps the rows in memory).

    def record(
        self, signals: Sequence[str], seconds: float, trigger: str = "immediate", divider: int = 1, timeout: float = 10.0
    ) -> Dict[str, object]:
        """Records `signals` (names as `piezoctl record --signals` takes
        them) for `seconds` from the trigger, every `divider`-th cycle:
        ``{"k": array, "NAME": array …, "trigger_k", "lost", "session"}``,
        `lost` counting the rows missing by k. Raises `Rejected` when the
        daemon refuses (another recording running, a signal its stage lacks)."""
        from .recording import signal_ids, trigger_args

        s = self.status()
        ids = signal_ids(list(signals), walking=s["stage"] == 0, axes=int(s["axes"]))
        names = [("" if messages.SIGNALS[i // 4] in messages.LOOP_SIGNALS else "xyz"[i % 4] + ".") + messages.SIGNALS[i // 4] for i in ids]
        batches = self._t.record_batches()
        next(batches)  # subscribed before the start
        reply = self._t.request(messages.command("record-start", trigger_args(trigger), [divider] + ids), 5.0)
        if reply.accepted != 1:
            raise Rejected(reply.code, messages.text(reply.text))
        session = reply.value
        ks, rows, trigger_k, end_k, lost = [], [], None, None, 0
        last = time.monotonic()
        try:
            for b in batches:
                if b is None or b.session != session:
                    if time.monotonic() - last > timeout:
                        raise TransportError(f"recording {session}: nothing for {timeout} s")
                    continue
                last = time.monotonic()
                if b.trigger_k != messages.NOT_TRIGGERED and trigger_k is None:
                    trigger_k = b.trigger_k
                    end_k = trigger_k + round(seconds * 1e9 / b.period_ns)
                for i in range(min(b.count, messages.RECORD_ROWS)):
                    k = b.k[i]
                    if trigger_k is None or k < trigger_k:
                        continue
                    if k >= end_k:
                        return self._recorded(names, ks, rows, trigger_k, lost, session)
                    if ks and k != ks[-1] + divider:
                        lost += (k - ks[-1]) // divider - 1
                    ks.append(k)
                    rows.append(list(b.values[i])[: len(ids)])
                if b.ended:
                    return self._recorded(names, ks, rows, trigger_k, lost, session)
        finally:
            try:
                self._send("record-stop")
            except Rejected:
                pass  # it had ended already

    @staticmethod
    def _recorded(names, ks, rows, trigger_k, lost, session) -> Dict[str, object]:
        values = np.array(rows, dtype=np.float64).reshape(len(rows), len(names))
        out: Dict[str, object] = {"k": np.array(ks, dtype=np.uint64)}
        out.update({n: values[:, j] for j, n in enumerate(names)})
        out.update({"trigger_k": trigger_k, "lost": lost, "session": session})
        return out

    def record_trigger(self) -> str:
        """Fires the running recording's `command` trigger."""
        return self._send("record-trigger")

    def record_stop(self) -> str:
        """Ends the running recording."""
        return self._send("record-stop")

    def save_blackbox(self, timeout: float = 30.0) -> str:
        """Has the daemon write its flight recorder's window to a dump now;
        returns the dump's path (read it with `piezod.blackbox.load`). On
        the daemon's host (iceoryx2) it returns once the dump is whole: the
        daemon answers when it orders the dump, which appears under its
        name (renamed from `.partial`) when written. Over Zenoh the dump is
        on the daemon's host, and its path is returned at once."""
        path = self._send("blackbox-save")
        if isinstance(self._t, transports.Iceoryx2):
            deadline = time.monotonic() + timeout
            while not os.path.isfile(os.path.join(path, "header.json")):
                if time.monotonic() > deadline:
                    raise TransportError(f"{path} was not written within {timeout} s")
                time.sleep(0.02)
        return path


def connect(
    instance: str,
    transport: str = "iceoryx2",
    endpoint: Optional[str] = None,
    host: Optional[str] = None,
    zenoh_config: Optional[str] = None,
) -> Client:
    """A client of `instance`: over iceoryx2 on the daemon's host, or over
    Zenoh through the piezod-bridge at `endpoint` (`host`: the bridge's
    --host, default any). `zenoh_config`: a Zenoh client configuration
    file (endpoint, user, password; deploy/zenoh/make-credentials.sh
    writes one per user), for a bridge that authenticates; requests are
    then sent as its user."""
    from . import transports

    if transport == "iceoryx2":
        return Client(transports.Iceoryx2(instance))
    if transport == "zenoh":
        if not endpoint and not zenoh_config:
            raise ValueError("transport='zenoh' needs endpoint='tcp/HOST:PORT' (a piezod-bridge's --listen) or zenoh_config=")
        return Client(transports.Zenoh(instance, endpoint, host, zenoh_config))
    raise ValueError(f"transport {transport!r}: expected 'iceoryx2' or 'zenoh'")
