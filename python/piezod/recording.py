"""The data recorder from Python: the names and triggers of a recording
(``signal_ids``, ``trigger_args``, used by ``Client.record``) and reading
its MCAP files (``piezoctl record --signals …
--out F.mcap``) into numpy.

A recording has one JSON channel per signal group: ``/x``, ``/y``, ``/z``
(each axis's signals) and ``/loop`` (the loop's: state, flags, wake_us, …);
every message is one cycle, ``{"k": …, "e_nm": …}``, null where the cycle
measured nothing (a fault). ``/recorder/loss`` holds one message per gap,
``/recorder/trigger`` the trigger's cycle; the metadata records
``piezod.recording`` (what was asked) and ``piezod.result`` (rows, lost,
complete, partial). See docs/recorder.md.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Dict, List

import numpy as np

__all__ = ["McapRecording", "read_mcap", "signal_ids", "trigger_args"]


@dataclass
class McapRecording:
    """A recording as numpy arrays, per group: ``groups["/y"]["e_nm"]``,
    with ``groups[topic]["k"]`` the loop's cycle and ``["t_ns"]`` the wall
    clock (the message's log time)."""

    groups: Dict[str, np.ndarray]
    #: ``piezod.recording`` and ``piezod.result`` (and any further) metadata.
    metadata: Dict[str, Dict[str, str]]
    #: Each gap: first_k, last_k, rows, cause (rt-ring, transport, writer).
    losses: List[dict] = field(default_factory=list)
    #: The cycle the trigger fired on, or None.
    trigger_k: "int | None" = None

    @property
    def complete(self) -> bool:
        return self.metadata.get("piezod.result", {}).get("complete") == "true"


def read_mcap(path: str, validate_crcs: bool = True) -> McapRecording:
    """Reads a recording; with ``validate_crcs`` (the default) a chunk
    whose CRC does not match raises ``mcap.exceptions.CRCValidationError``."""
    from mcap.reader import make_reader

    columns: Dict[str, Dict[str, list]] = {}
    losses: List[dict] = []
    trigger_k = None
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=validate_crcs)
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        for _schema, channel, message in reader.iter_messages(log_time_order=False):
            row = json.loads(message.data)
            if channel.topic == "/recorder/loss":
                losses.append(row)
                continue
            if channel.topic == "/recorder/trigger":
                trigger_k = int(row["k"])
                continue
            group = columns.setdefault(channel.topic, {"t_ns": []})
            group["t_ns"].append(message.log_time)
            for name, value in row.items():
                group.setdefault(name, []).append(np.nan if value is None else value)
    groups = {}
    for topic, cols in columns.items():
        dtype = [(n, np.int64 if n in ("k", "t_ns") else np.float64) for n in cols]
        arr = np.zeros(len(cols["t_ns"]), dtype=dtype)
        for n, values in cols.items():
            arr[n] = values
        groups[topic] = np.sort(arr, order="k")
    return McapRecording(groups, metadata, losses, trigger_k)


def signal_ids(names: List[str], walking: bool, axes: int) -> List[int]:
    """The wire ids of signal names as `piezoctl record --signals` takes
    them: ``e_nm`` every axis the stage has, ``y.e_nm`` one, ``state`` the
    loop's (the daemon checks each against its stage)."""
    from .messages import LOOP_SIGNALS, SIGNALS, WALKING_SIGNALS

    out: List[int] = []
    for name in names:
        axis_name, _, quantity = name.rpartition(".")
        if quantity not in SIGNALS:
            raise ValueError(f"unknown signal {name!r}: expected one of {', '.join(SIGNALS)}")
        if axis_name:
            chosen = ["xyz".index(axis_name)] if axis_name in ("x", "y", "z") else None
            if chosen is None:
                raise ValueError(f"{name!r}: the axis is x, y or z")
        elif quantity in LOOP_SIGNALS or (walking and quantity in WALKING_SIGNALS):
            chosen = [0]
        else:
            chosen = list(range(axes))
        for a in chosen:
            sid = SIGNALS.index(quantity) * 4 + a
            if sid not in out:
                out.append(sid)
    return out


def trigger_args(text: str) -> List[float]:
    """record-start's four trigger arguments for ``immediate``, ``command``,
    ``fault``, ``trial`` or a threshold (``x.e_nm>50``, ``<``, ``<>``; an
    unqualified per-axis signal is x's)."""
    from .messages import EDGES, TRIGGER_KINDS

    text = text.strip()
    if text in TRIGGER_KINDS and text != "threshold":
        return [float(TRIGGER_KINDS[text]), 0.0, 0.0, 0.0]
    for op in ("<>", ">", "<"):
        if op in text:
            name, level = (t.strip() for t in text.split(op, 1))
            (sid,) = signal_ids([name if "." in name else f"x.{name}"], walking=False, axes=1)
            return [float(TRIGGER_KINDS["threshold"]), float(sid), float(EDGES[op]), float(level)]
    raise ValueError(f"trigger {text!r}: expected immediate, command, fault, trial, or SIGNAL>LEVEL, <, <>")
