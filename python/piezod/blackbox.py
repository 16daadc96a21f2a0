"""Reading piezod's flight-recorder dumps (``NAME.blackbox`` directories).

A dump is plain files: ``header.json`` (the profile as it ran, the build,
the device, why it was written), ``cycles.npy`` (one row per cycle, every
state: the raw device readings as returned, what was written, the
lifecycle), ``changes.json`` (every change with the cycle ``k`` it was
applied before) and each change's buffers as ``changes/N-NAME.npy``. numpy
reads them without this module; this module only puts them together.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from typing import Any, Dict, List

import numpy as np

__all__ = ["Recording", "Change", "load", "STATES", "FAULTS"]

#: ``cycles["state"]``: the lifecycle after the cycle.
STATES = {0: "unconfigured", 1: "inactive", 2: "active", 3: "fault", 4: "stopping"}

#: ``cycles["fault"]``: the fault the loop holds after the cycle.
FAULTS = {
    0: "none", 1: "encoder error", 2: "capacitive error", 3: "DAC error", 4: "cycle error",
    5: "non-finite reading", 6: "encoder jump", 7: "encoder stuck", 8: "following error",
    9: "outside travel", 10: "overruns", 11: "late",
}


@dataclass
class Change:
    """A change the RT thread applied before cycle ``k``."""

    k: int
    kind: str
    fields: Dict[str, Any]
    arrays: Dict[str, np.ndarray] = field(default_factory=dict)


@dataclass
class Recording:
    """A dump: its header, one row per cycle, and its changes."""

    header: Dict[str, Any]
    cycles: np.ndarray
    changes: List[Change]

    @property
    def t_s(self) -> np.ndarray:
        """Each cycle's wake-up in seconds from the first."""
        wake = self.cycles["wake_ns"].astype(np.int64)
        return (wake - wake[0]) / 1e9 if len(wake) else wake.astype(float)

    @property
    def complete(self) -> bool:
        """Whether the recorder kept every cycle (its writer never fell behind)."""
        return self.header.get("incomplete_from") is None


def load(path: str) -> Recording:
    """Reads the dump directory ``path``."""
    with open(os.path.join(path, "header.json"), encoding="utf-8") as f:
        header = json.load(f)
    if header.get("format") != "piezod-blackbox/1":
        raise ValueError(f"{path}: format {header.get('format')!r}, this reader knows piezod-blackbox/1")
    cycles = np.load(os.path.join(path, "cycles.npy"))
    with open(os.path.join(path, "changes.json"), encoding="utf-8") as f:
        listed = json.load(f)
    changes = [
        Change(
            k=int(c["k"]),
            kind=c["kind"],
            fields=c["fields"] or {},
            arrays={name: np.load(os.path.join(path, file)) for name, file in c["arrays"].items()},
        )
        for c in listed
    ]
    return Recording(header=header, cycles=cycles, changes=changes)
