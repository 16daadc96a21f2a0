"""A raster fly scan on the nanopositioner: `prepare` loads the raster as a
wave (docs/waves.md) and plays it until the IIC has learned it for
`learn_iterations` trials, `kickoff` arms the data recorder on the frame
clock, `complete` waits for the frames, and `collect` gives one event per
pixel-clock pulse: each axis's measured position, reference and error at
that cycle, with its pixel, line and frame.

The pulses are the daemon's own (computed in its RT loop, the lines it
drives); the positions are the recorder's rows of the pulses' cycles, so an
event is exactly what the stage did when the detector was told to take
the pixel.
"""

import asyncio
import math
import time
from collections.abc import AsyncGenerator
from dataclasses import dataclass, field
from functools import cached_property
from typing import Dict, List, Optional

import numpy as np
from ophyd_async.core import KICKED_OFF, FlyableLogic, StandardFlyable, WatcherUpdate

from .. import Rejected, messages
from .link import StageLink
from .motor import Fault

#: The recorder's trigger: the frame clock's rising edge (`lines` is 7 at a
#: frame's first cycle, at most 3 without the frame bit).
FRAME_TRIGGER = f"lines>{messages.LINE_FRAME_CLOCK - 0.5}"


@dataclass(frozen=True)
class RasterScan:
    """What `prepare` takes: the raster of docs/waves.md and how long to fly."""

    pixels: int
    lines: int
    width_nm: float
    height_nm: float
    pixel_dwell_s: float
    centre_nm: tuple = (0.0, 0.0)
    #: Each clock pulse; `None`: one loop cycle.
    pulse_width_s: Optional[float] = None
    frames: int = 1
    #: Trials the IIC learns the raster before the frames are taken.
    learn_iterations: int = 10
    fast: str = "x"
    slow: str = "y"

    def wave(self, rate_hz: float) -> Dict:
        """The wave file's content (`piezod.waves`)."""
        return {"raster": {
            "fast": self.fast, "slow": self.slow, "pixels": self.pixels, "lines": self.lines,
            "width_nm": self.width_nm, "height_nm": self.height_nm, "centre_nm": list(self.centre_nm),
            "pixel_dwell_s": self.pixel_dwell_s,
            "pulse_width_s": self.pulse_width_s if self.pulse_width_s is not None else 1.0 / rate_hz,
        }}

    def frame_cycles(self, rate_hz: float) -> int:
        """A frame's loop cycles: each line traced and retraced in `pixels` dwells."""
        return self.lines * 2 * self.pixels * round(self.pixel_dwell_s * rate_hz)

    @property
    def pulses(self) -> int:
        return self.frames * self.pixels * self.lines


@dataclass
class RasterCtx:
    scan: RasterScan
    rate_hz: float
    #: The recorder's rows once the frames are taken.
    rows: Dict[str, np.ndarray] = field(default_factory=dict)
    #: Wall-clock time of the last row.
    end_time: float = 0.0


def pixel_rows(lines: np.ndarray) -> np.ndarray:
    """The rows where the pixel clock rises (the first row counts when it is
    high: the recording starts at the frame clock, which starts a pixel)."""
    high = (lines.astype(np.int64) & messages.LINE_PIXEL_CLOCK) != 0
    return np.flatnonzero(high & ~np.concatenate(([False], high[:-1])))


@dataclass
class RasterLogic(FlyableLogic[RasterScan, RasterCtx]):
    link: StageLink
    axes: str
    rate_hz: float = math.nan

    async def ensure_stopped(self) -> None:
        """Stops a playing wave at the end of its period."""
        try:
            shown = await self.link.call(lambda c: c.show_wave())
        except Rejected:
            return  # none loaded
        if shown.endswith("; playing"):
            await self.link.call(lambda c: c.stop_wave())

    async def prepare_to_fly(
        self, name: str, value: RasterScan, previous_ctx: Optional[RasterCtx]
    ) -> AsyncGenerator[RasterCtx | WatcherUpdate, None]:
        ctx = RasterCtx(value, self.rate_hz)
        yield ctx
        wave = value.wave(self.rate_hz)
        await self.link.call(lambda c: c.load_wave(wave))
        await self.link.call(lambda c: c.start_wave())
        await self._learned(value.learn_iterations, timeout_s=60.0)

    async def _learned(self, iterations: int, timeout_s: float) -> None:
        """Until the IIC has learned the wave for `iterations` trials: counted
        while its pixel clock plays and the axis learns (a new trial length
        identifies G_m on its bins first), from the latest restart."""
        deadline = time.monotonic() + timeout_s
        done, last = 0, None
        while done < iterations:
            if time.monotonic() > deadline:
                raise TimeoutError(f"the IIC learned the raster for {done} of {iterations} trials in {timeout_s} s")
            s = self.link.status
            if s["state_name"] == "fault":
                raise Fault(f"the loop faulted while the raster was learned: {s['fault']}")
            it = int(s["iic_iteration"])
            # A clock in the last 0.1 s: batches come as the daemon drains its ring, some without one.
            playing = self.link.clocked_within(round(0.1 * self.rate_hz))
            if not (playing and s["iic_state_name"] == "learning"):
                done, last = 0, None
            elif last is not None and it >= last:
                done += it - last
                last = it
            else:
                done, last = 0, it  # learning (re)started
            await asyncio.sleep(0.05)

    async def fly(self, ctx: RasterCtx) -> AsyncGenerator[object, None]:
        scan = ctx.scan
        signals = [f"{a}.{q}" for a in self.axes for q in ("y_nm", "r_nm", "e_nm")] + ["lines"]
        seconds = scan.frames * scan.frame_cycles(ctx.rate_hz) / ctx.rate_hz
        recording = asyncio.ensure_future(
            self.link.call(lambda c: c.record(signals, seconds, trigger=FRAME_TRIGGER, timeout=seconds + 10.0))
        )
        yield KICKED_OFF
        rows = await recording
        ctx.end_time = time.time()
        if rows["lost"]:
            raise RuntimeError(f"the recorder lost {rows['lost']} rows of the frames")
        got = len(pixel_rows(rows["lines"]))
        if got != scan.pulses:
            raise RuntimeError(f"{got} pixel-clock pulses in {scan.frames} frames, expected {scan.pulses}")
        ctx.rows = rows


class RasterFlyer(StandardFlyable[RasterScan, RasterCtx]):
    """`stage.raster`: stage, prepare(RasterScan), kickoff, complete,
    collect (bluesky's EventCollectable), unstage (stops the wave)."""

    def __init__(self, link: StageLink, axes: str, name: str = "") -> None:
        self._link, self._axes = link, axes
        super().__init__(name=name)

    def configure_from(self, rate_hz: float) -> None:
        self.logic.rate_hz = rate_hz

    @cached_property
    def logic(self) -> RasterLogic:
        return RasterLogic(self._link, self._axes)

    def _keys(self) -> List[str]:
        n = self.name
        per_axis = [f"{n}-{a}{s}" for a in self._axes for s in ("", "-setpoint", "-error")]
        return per_axis + [f"{n}-pixel", f"{n}-line", f"{n}-frame", f"{n}-k"]

    def describe_collect(self) -> Dict[str, Dict]:
        source = f"piezod://{self._link.instance}/raster"
        keys = {k: {"source": source, "dtype": "number", "shape": [], "units": "nm"} for k in self._keys()}
        for k in self._keys()[-4:]:
            keys[k] = {"source": source, "dtype": "integer", "shape": []}
        return {self.name: keys}

    def collect(self):
        """One event per pixel-clock pulse of the last fly."""
        ctx = self._ctx
        if ctx is None or not ctx.rows:
            return
        scan, rows = ctx.scan, ctx.rows
        at = pixel_rows(rows["lines"])
        k = rows["k"]
        names = self._keys()
        for n, i in enumerate(at):
            values: List[object] = []
            for a in self._axes:
                values += [float(rows[f"{a}.{q}"][i]) for q in ("y_nm", "r_nm", "e_nm")]
            values += [n % scan.pixels, (n // scan.pixels) % scan.lines, n // (scan.pixels * scan.lines), int(k[i])]
            t = ctx.end_time - float(k[-1] - k[i]) / ctx.rate_hz
            yield {"data": dict(zip(names, values)), "timestamps": {key: t for key in names}, "time": t}
