"""piezod in bluesky: an ophyd-async device per stage (`pip install ./python[bluesky]`).

    from bluesky import RunEngine
    from bluesky.plans import scan
    from ophyd_async.core import init_devices
    from piezod.bluesky import Nanopositioner, RasterScan, fly_raster

    RE = RunEngine()
    with init_devices():
        stage = Nanopositioner("nanopositioner")       # transport="zenoh", endpoint=… from another host
    RE(hold(stage))                                    # the profile's triangle off: the stage holds
    RE(scan([], stage.x, -2000, 2000, 5))              # each point on target before it is read
    RE(fly_raster(stage.raster, RasterScan(pixels=64, lines=64, width_nm=6000, height_nm=6000,
                                           pixel_dwell_s=150e-6)))

`WalkingPiezo(instance)` has one motor, `.position`. A `set` completes when
the axis is on target (the daemon's window and settling time), fails with
`piezod.Rejected` when the daemon refuses the move (its code and reason:
beyond the travel, a wave playing) and with `Fault` when the loop faults.
"""

import bluesky.plan_stubs as bps
import bluesky.preprocessors as bpp

from .link import Gone, StageLink
from .motor import Fault, Motor
from .raster import RasterFlyer, RasterScan
from .stages import Nanopositioner, WalkingPiezo, disconnect

__all__ = [
    "Nanopositioner", "WalkingPiezo", "Motor", "RasterFlyer", "RasterScan", "Fault", "Gone", "StageLink",
    "disconnect", "fly_raster", "hold",
]


def hold(stage: Nanopositioner):
    """A plan: the nanopositioner's triangles off, every axis held at its centre."""
    (done,) = yield from bps.wait_for([stage.hold])
    done.result()  # the daemon's refusal, if it refused


def fly_raster(flyer: RasterFlyer, scan: RasterScan, md=None):
    """A plan: one run with a stream of an event per pixel-clock pulse.
    The flyer is staged itself (bluesky's stage_decorator stages a device's
    root, the stage, whose readables do not include its flyer)."""

    @bpp.run_decorator(md={"plan_name": "fly_raster", "raster": scan.wave(flyer.logic.rate_hz)["raster"], **(md or {})})
    def inner():
        yield from bps.stage(flyer, wait=True)
        yield from bps.prepare(flyer, scan, wait=True)
        yield from bps.kickoff(flyer, wait=True)
        yield from bps.complete(flyer, wait=True)
        yield from bps.collect(flyer)

    return (yield from bpp.finalize_wrapper(inner(), bps.unstage(flyer)))
