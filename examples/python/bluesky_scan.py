"""A step scan and a raster fly scan of a running nanopositioner with
bluesky's RunEngine (`pip install "./python[bluesky]"`; docs/bluesky.md).

    python bluesky_scan.py --instance nanopositioner
    python bluesky_scan.py --instance nanopositioner --zenoh tcp/10.0.0.2:7447

Holds the stage (its triangle off), steps x over five points and prints
each readback against its setpoint, then flies an 8 × 8 raster and prints
the error at its pixel-clock pulses. Exits non-zero when a point was not on
target or a pixel was missing.
"""

import argparse
import math
import sys

from bluesky import RunEngine
from bluesky.plans import scan
from event_model import unpack_event_page
from ophyd_async.plan_stubs import ensure_connected

from piezod.bluesky import Nanopositioner, RasterScan, fly_raster, hold


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--instance", default="nanopositioner")
    p.add_argument("--zenoh", metavar="ENDPOINT", help="through the piezod-bridge at ENDPOINT")
    a = p.parse_args()
    transport = dict(transport="zenoh", endpoint=a.zenoh) if a.zenoh else {}
    RE = RunEngine({})
    events = []
    # A step scan emits events, a flyer's collect pages of them.
    RE.subscribe(lambda name, doc: events.extend([doc] if name == "event" else unpack_event_page(doc) if name == "event_page" else []))
    stage = Nanopositioner(a.instance, name="stage", **transport)
    RE(ensure_connected(stage))
    try:
        RE(hold(stage))
        RE(scan([], stage.x, -2000.0, 2000.0, 5))
        window = stage.x.setup.window_nm
        steps = [(e["data"]["stage-x"], e["data"]["stage-x-reference"]) for e in events]
        for got, target in steps:
            print(f"x at {target:8.1f} nm: readback {got:9.2f} nm")
        on_target = all(abs(got - target) <= window for got, target in steps)
        events.clear()
        raster = RasterScan(pixels=8, lines=8, width_nm=4000.0, height_nm=4000.0, pixel_dwell_s=1.2e-3)
        RE(fly_raster(stage.raster, raster))
        errors = [e["data"]["stage-raster-x-error"] for e in events]
        rms = math.sqrt(sum(x * x for x in errors) / max(len(errors), 1))
        print(f"raster: {len(errors)} pixel pulses of {raster.pulses}, error {rms:.2f} nm rms at them")
    finally:
        stage.link.close()
    return 0 if on_target and len(errors) == raster.pulses else 1


if __name__ == "__main__":
    sys.exit(main())
