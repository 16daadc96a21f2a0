"""One axis of a stage as an ophyd-async motor: Movable (a `set` completes
when the axis is on target, or fails with the daemon's refusal or its
fault), Locatable, Stoppable, Subscribable, Checkable.

The daemon is the one authority on what a move may do: a target beyond
the travel is sent and refused by it (`piezod.Rejected`, its code and
reason), so a plan sees the same refusal `piezoctl` does. The travel
limits are shown as configuration (`low_limit_travel`, `high_limit_travel`,
from the profile the daemon runs).
"""

import asyncio
import math
import time
from dataclasses import dataclass
from functools import cached_property
from typing import Optional

from ophyd_async.core import (
    MovableLogic,
    SignalR,
    SignalRW,
    SoftSignalBackend,
    StandardMovable,
    StandardReadable,
    TimeoutCalculator,
    soft_signal_r_and_setter,
)
from ophyd_async.core import StandardReadableFormat as Format

from .. import Rejected
from .link import StageLink

#: How often a subscription to a motor's readback is updated, s.
POLL_S = 0.05
#: Added to a move's expected time before it times out, s.
SLACK_S = 5.0


class Fault(RuntimeError):
    """The loop faulted while an axis moved (the daemon's fault text)."""


@dataclass(frozen=True)
class AxisSetup:
    """What a motor takes from the profile the daemon runs."""

    axis: str
    low_nm: float
    high_nm: float
    #: The speed of a move, µm/s; `None` where the profile fixes it.
    speed_um_s: float
    speed_settable: bool
    window_nm: float
    settle_s: float
    #: The longest a move may wait before it starts (the nanopositioner's
    #: next trial boundary), s.
    start_s: float


def _rw(datatype, units: str, setter=None):
    """A soft signal whose value the device can also set without the setter."""
    backend = SoftSignalBackend(datatype, units=units, setter=setter)
    return SignalRW(backend=backend), backend


@dataclass
class AxisLogic(MovableLogic[float]):
    """How an axis moves: the setpoint sent, then the on-target flag waited for."""

    motor: "Motor"

    async def move(self, new_position: float, timeout: TimeoutCalculator) -> None:
        await self.setpoint.set(new_position, timeout=timeout())
        await self.motor.wait_on_target(new_position, timeout())

    async def calculate_timeout(self, old_position: float, new_position: float) -> Optional[float]:
        return self.motor.expected_s(old_position, new_position) + SLACK_S

    async def check_move(self, new_position: float) -> None:
        if not math.isfinite(new_position):
            raise ValueError(f"{self.motor.name}: a target must be finite, not {new_position}")

    async def ensure_stopped(self) -> None:
        await self.motor.hold()


class Motor(StandardReadable, StandardMovable[float]):
    """Axis `axis` (0 x, 1 y, 2 z) of the stage `link` watches and steers."""

    def __init__(self, link: StageLink, axis: int, name: str = "") -> None:
        self._link, self._axis = link, axis
        self._setup: Optional[AxisSetup] = None
        now = lambda: link.axis(axis)  # noqa: E731: the newest sample, read by each getter
        with self.add_children_as_readables(Format.HINTED_UNCACHED_SIGNAL):
            self.user_readback, _ = soft_signal_r_and_setter(
                float, units="nm", precision=3, getter=lambda: now().y_nm, poll_period=POLL_S
            )
        with self.add_children_as_readables(Format.UNCACHED_SIGNAL):
            self.reference, _ = soft_signal_r_and_setter(float, units="nm", precision=3, getter=lambda: now().r_nm)
            self.error, _ = soft_signal_r_and_setter(float, units="nm", precision=3, getter=lambda: now().e_nm)
            self.on_target, _ = soft_signal_r_and_setter(bool, getter=lambda: now().on_target)
        with self.add_children_as_readables(Format.CONFIG_SIGNAL):
            self.velocity, self._velocity = _rw(float, "um/s", self._speed)
            self.on_target_window, self._window = _rw(float, "nm", self._on_target_window)
            self.on_target_settle, self._settle = _rw(float, "s", self._on_target_settle)
            self.low_limit_travel, self._low = soft_signal_r_and_setter(float, units="nm")
            self.high_limit_travel, self._high = soft_signal_r_and_setter(float, units="nm")
        self.user_setpoint, self._setpoint = _rw(float, "nm", self._command)
        super().__init__(name=name)

    @cached_property
    def logic(self) -> AxisLogic:
        return AxisLogic(setpoint=self.user_setpoint, readback=self.user_readback, motor=self)

    def configure_from(self, setup: AxisSetup) -> None:
        """The profile's values, once the stage is connected."""
        self._setup = setup
        self._velocity.set_value(setup.speed_um_s)
        self._window.set_value(setup.window_nm)
        self._settle.set_value(setup.settle_s)
        self._low(setup.low_nm)
        self._high(setup.high_nm)
        self._setpoint.set_value(self._link.axis(self._axis).r_nm)

    @property
    def setup(self) -> AxisSetup:
        if self._setup is None:
            raise RuntimeError(f"{self.name}: connect the stage first")
        return self._setup

    # The setters: each sends its request and raises the daemon's refusal.

    async def _command(self, target_nm: float) -> None:
        speed = self._velocity.reading["value"] if self.setup.speed_settable else 0.0
        axis = self.setup.axis
        await self._link.call(lambda c: c.set_setpoint(target_nm, abs(speed), axis=axis))

    def _speed(self, um_s: float) -> None:
        if not self.setup.speed_settable:
            raise ValueError(f"{self.name}: the nanopositioner moves at its profile's iic.setpoint_speed_nm_s")
        if not um_s > 0:
            raise ValueError(f"{self.name}: a move's speed must be > 0 µm/s, not {um_s}")

    async def _on_target_window(self, window_nm: float) -> None:
        settle, axis = self._settle.reading["value"], self.setup.axis
        await self._link.call(lambda c: c.set_on_target(window_nm, settle, axis=axis))

    async def _on_target_settle(self, settle_s: float) -> None:
        window, axis = self._window.reading["value"], self.setup.axis
        await self._link.call(lambda c: c.set_on_target(window, settle_s, axis=axis))

    # What a move waits for.

    def expected_s(self, from_nm: float, to_nm: float) -> float:
        """How long a move should take: its start, the ramp, the settling."""
        s = self.setup
        speed_nm_s = abs(self._velocity.reading["value"]) * 1e3
        return s.start_s + abs(to_nm - from_nm) / max(speed_nm_s, 1e-9) + self._settle.reading["value"]

    async def wait_on_target(self, target_nm: float, timeout_s: Optional[float]) -> None:
        """Until the axis is on target at `target_nm` (its flag, with the
        reference there: where it stood before does not count); raises
        `Fault` when the loop faults, `TimeoutError` after `timeout_s`."""
        deadline = math.inf if timeout_s is None else time.monotonic() + timeout_s
        while True:
            now = self._link.axis(self._axis)
            if now.on_target and abs(now.r_nm - target_nm) <= 1e-9 * max(abs(target_nm), 1.0):
                return
            status = self._link.status
            if status["state_name"] == "fault":
                raise Fault(f"{self.name}: the loop faulted moving to {target_nm} nm: {status['fault']}")
            if time.monotonic() > deadline:
                why = "" if now.still else " (its reference still moves: a triangle or a wave plays on this axis?)"
                raise TimeoutError(
                    f"{self.name}: not on target at {target_nm} nm within {timeout_s:.1f} s: "
                    f"reference {now.r_nm:.1f} nm, error {now.e_nm:.1f} nm{why}"
                )
            await asyncio.sleep(0.005)

    async def hold(self) -> None:
        """Stops where the reference is now (the stage holds there), and
        waits until the reference stands still."""
        here = self._link.axis(self._axis).r_nm
        try:
            await self._command(here)
        except Rejected as refused:
            raise RuntimeError(f"{self.name}: the daemon did not take the stop at {here} nm: {refused}") from refused
        self._setpoint.set_value(here)
        deadline = time.monotonic() + self.setup.start_s + SLACK_S
        while not self._link.axis(self._axis).still and time.monotonic() < deadline:
            await asyncio.sleep(0.005)


def readable_of(link: StageLink, key: str, datatype=float, units: Optional[str] = None) -> SignalR:
    """A signal reading `key` of the stage's newest status."""
    signal, _ = soft_signal_r_and_setter(datatype, units=units, getter=lambda: datatype(link.status[key]))
    return signal
