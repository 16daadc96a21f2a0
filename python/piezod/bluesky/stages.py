"""The stages as ophyd-async devices: a nanopositioner with a motor per axis
(and a raster flyer), a walking piezo with one motor for its position.
Each reads the loop's rms, state and fault; connecting opens the link to
the daemon and takes the limits, speeds and on-target windows from the
profile it runs.
"""

import asyncio
import tomllib
from typing import Dict, Optional

from ophyd_async.core import DeviceConnector, StandardReadable
from ophyd_async.core import StandardReadableFormat as Format

from .. import connect
from .link import StageLink
from .motor import AxisSetup, Motor, readable_of

#: `Status.stage` of each kind.
WALKING, NANOPOSITIONER = 0, 1


class _LinkConnector(DeviceConnector):
    """Connecting a stage opens its link first, then its signals."""

    async def connect_real(self, device, timeout: float, force_reconnect: bool):
        run = await asyncio.to_thread(device.link.open, timeout)
        device.configure_from(run, tomllib.loads(run["profile"]["toml"]))
        await super().connect_real(device, timeout, force_reconnect)


def _key(profile: Dict, dotted: str):
    value = profile
    for part in dotted.split("."):
        if not isinstance(value, dict) or part not in value:
            raise KeyError(f"the daemon's profile has no {dotted}")
        value = value[part]
    return value


class _Stage(StandardReadable):
    """What both stages read: the loop's rms, state and fault."""

    KIND = -1

    def __init__(self, link: StageLink, name: str) -> None:
        self.link = link
        with self.add_children_as_readables(Format.UNCACHED_SIGNAL):
            self.rms_error = readable_of(self.link, "rms_error_nm", units="nm")
            self.state = readable_of(self.link, "state_name", str)
            self.fault = readable_of(self.link, "fault", str)
        super().__init__(name=name, connector=_LinkConnector())

    def configure_from(self, run: Dict, profile: Dict) -> None:
        stage = self.link.status["stage"]
        if stage != self.KIND:
            raise TypeError(f"{self.name}: '{self.link.instance}' runs another stage (status stage {stage})")


def _how(transport: str, endpoint: Optional[str], host: Optional[str], zenoh_config: Optional[str]) -> Dict:
    return dict(transport=transport, endpoint=endpoint, host=host, zenoh_config=zenoh_config)


class WalkingPiezo(_Stage):
    """The walking piezo of `instance`; `.position` moves it (at its
    `velocity`, the profile's `reference.velocity_um_s` to begin with) within
    `reference.min_position_nm`…`max_position_nm`."""

    KIND = WALKING

    def __init__(self, instance: str, transport: str = "iceoryx2", endpoint: Optional[str] = None,
                 host: Optional[str] = None, zenoh_config: Optional[str] = None, name: str = "") -> None:
        how = _how(transport, endpoint, host, zenoh_config)
        self.link = StageLink(instance, **how)
        with self.add_children_as_readables():
            self.position = Motor(self.link, 0)
        super().__init__(self.link, name)

    def configure_from(self, run: Dict, profile: Dict) -> None:
        super().configure_from(run, profile)
        speed = abs(_key(profile, "reference.velocity_um_s")) or 10.0
        self.position.configure_from(AxisSetup(
            axis="x",
            low_nm=_key(profile, "reference.min_position_nm"),
            high_nm=_key(profile, "reference.max_position_nm"),
            speed_um_s=speed,
            speed_settable=True,
            window_nm=_key(profile, "loop.on_target_window_nm"),
            settle_s=_key(profile, "loop.on_target_settle_s"),
            start_s=0.0,
        ))


class Nanopositioner(_Stage):
    """The nanopositioner of `instance`: `.x` (and `.y`, `.z` where it has
    them; `axes` says how many, read from the daemon when not given), each
    moving at the profile's `iic.setpoint_speed_nm_s` within ±`travel_nm`
    of its axis; `.raster` flies a raster wave with its pixel clock.

    A `set` needs the axis's reference still: the profile's triangle
    scans it until `hold()` (or `set_triangle(0)`) stops it there."""

    KIND = NANOPOSITIONER

    def __init__(self, instance: str, transport: str = "iceoryx2", endpoint: Optional[str] = None,
                 host: Optional[str] = None, zenoh_config: Optional[str] = None, axes: Optional[int] = None,
                 name: str = "") -> None:
        from .raster import RasterFlyer

        how = _how(transport, endpoint, host, zenoh_config)
        if axes is None:
            with connect(instance, **how) as client:
                axes = int(client.status()["axes"])
        self.link = StageLink(instance, **how)
        self.axes = "xyz"[:axes]
        with self.add_children_as_readables():
            for i, a in enumerate(self.axes):
                setattr(self, a, Motor(self.link, i))
        self.raster = RasterFlyer(self.link, self.axes)
        super().__init__(self.link, name)

    def configure_from(self, run: Dict, profile: Dict) -> None:
        super().configure_from(run, profile)
        status = self.link.status
        if int(status["axes"]) != len(self.axes):
            raise TypeError(f"{self.name}: the stage has {status['axes']} axes, the device {len(self.axes)}")
        rate = float(run["sample_rate_hz"])
        # A move starts at the next trial boundary, its feed-forward faded in.
        start_s = 2.0 * int(status["iic_trial_samples"]) / rate + 0.02
        speed = _key(profile, "iic.setpoint_speed_nm_s") / 1e3
        for a in self.axes:
            travel = _key(profile, "iic.travel_nm" if a == "x" else f"iic.{a}.travel_nm")
            getattr(self, a).configure_from(AxisSetup(
                axis=a, low_nm=-travel, high_nm=travel, speed_um_s=speed, speed_settable=False,
                window_nm=_key(profile, "loop.on_target_window_nm"),
                settle_s=_key(profile, "loop.on_target_settle_s"), start_s=start_s,
            ))
        self.raster.configure_from(rate)

    async def hold(self) -> None:
        """Every axis's triangle off (amplitude 0): the stage holds its centres."""
        for a in self.axes:
            await self.link.call(lambda c, a=a: c.set_triangle(0.0, axis=a))


async def disconnect(stage: _Stage) -> None:
    """Closes the stage's link (its threads and clients)."""
    await asyncio.to_thread(stage.link.close)

