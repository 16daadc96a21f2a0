"""Wave tables (docs/waves.md) as the daemon takes them: a wave file
(TOML; reading one needs Python ≥ 3.11's tomllib) or the same as a dict,
its `points` files read, encoded in the numbers of the `wave` crate's wire
form (daemon/wave/src/wire.rs). The daemon decodes, compiles and checks the
numbers itself; this side refuses only what it cannot encode (an unknown
key, a missing one, a segment kind that does not exist).

    stage.load_wave("examples/waves/raster-64.toml")
    stage.load_wave({"x": {"segments": [{"kind": "sine", "amplitude_nm": 500.0,
                                          "frequency_hz": 100.0, "duration_s": 0.1}]}})
"""

import os
import pathlib
from typing import List, Union

MAGIC = 5718358.0
VERSION = 1.0

# Each kind's code and fields in their wire order (wave::Segment), with the defaults a file may leave out.
SEGMENTS = {
    "line": (1, ["from_nm", "to_nm", "duration_s"]),
    "ramp": (2, ["from_nm", "to_nm", "duration_s", "smooth_s"]),
    "sine": (3, ["amplitude_nm", "frequency_hz", "phase_deg", "centre_nm", "duration_s"]),
    "triangle": (4, ["amplitude_nm", "frequency_hz", "phase_deg", "centre_nm", "duration_s"]),
}
SEGMENT_DEFAULTS = {"phase_deg": 0.0, "centre_nm": 0.0}
AXES = ["x", "y", "z"]
RASTER = ["fast", "slow", "pixels", "lines", "width_nm", "height_nm", "centre_nm", "pixel_dwell_s", "pulse_width_s"]


def read(path: Union[str, os.PathLike]) -> dict:
    """A wave file, each `points` segment's `file` (relative to it) read into `values_nm`."""
    import tomllib  # Python ≥ 3.11

    path = pathlib.Path(path)
    wave = tomllib.loads(path.read_text())
    for axis in AXES:
        for seg in wave.get(axis, {}).get("segments", []):
            if seg.get("kind") == "points" and "file" in seg:
                if seg.get("values_nm"):
                    raise ValueError(f"{path}: a points segment has values_nm and file: one of them")
                seg["values_nm"] = _numbers(path.parent / seg.pop("file"))
    return wave


def _numbers(path: pathlib.Path) -> List[float]:
    out = []
    for n, line in enumerate(path.read_text().splitlines(), 1):
        for word in line.split("#")[0].replace(",", " ").split():
            try:
                out.append(float(word))
            except ValueError:
                raise ValueError(f"{path} line {n}: '{word}' is not a number") from None
    return out


def _only(d: dict, allowed, where: str):
    unknown = set(d) - set(allowed)
    if unknown:
        raise ValueError(f"{where}: unknown key(s) {sorted(unknown)}")


def encode(wave: dict) -> List[float]:
    """The wave's numbers, as `wave::wire::encode` makes them."""
    _only(wave, ["divider", "cycles", "raster", *AXES], "wave")
    out = [MAGIC, VERSION, float(wave.get("divider", 1)), float(wave.get("cycles", 0))]
    axes = [(i, wave[a]) for i, a in enumerate(AXES) if a in wave]
    out.append(float(len(axes)))
    for i, a in axes:
        where = AXES[i]
        _only(a, ["offset_nm", "scale", "segments"], where)
        segments = a["segments"]
        out += [float(i), float(a.get("offset_nm", 0.0)), float(a.get("scale", 1.0)), float(len(segments))]
        for n, seg in enumerate(segments, 1):
            out += _segment(seg, f"{where} segment {n}")
    raster = wave.get("raster")
    if raster is None:
        out.append(0.0)
    else:
        _only(raster, RASTER, "raster")
        r = {"fast": "x", "slow": "y", "centre_nm": [0.0, 0.0], **raster}
        out += [1.0, float(AXES.index(r["fast"])), float(AXES.index(r["slow"])), float(r["pixels"]), float(r["lines"]),
                float(r["width_nm"]), float(r["height_nm"]), *map(float, r["centre_nm"]),
                float(r["pixel_dwell_s"]), float(r["pulse_width_s"])]
    return out


def _segment(seg: dict, where: str) -> List[float]:
    kind = seg.get("kind")
    if kind == "points":
        _only(seg, ["kind", "values_nm", "dt_s"], where)
        values = [float(v) for v in seg.get("values_nm", [])]
        return [5.0, float(seg["dt_s"]), float(len(values)), *values]
    if kind not in SEGMENTS:
        raise ValueError(f"{where}: no segment kind {kind!r} ({', '.join([*SEGMENTS, 'points'])})")
    code, fields = SEGMENTS[kind]
    _only(seg, ["kind", *fields], where)
    try:
        return [float(code), *(float(seg[f] if f in seg else SEGMENT_DEFAULTS[f]) for f in fields)]
    except KeyError as e:
        raise ValueError(f"{where} ({kind}): {e.args[0]} is missing") from None
