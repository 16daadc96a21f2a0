"""One daemon instance as the bluesky devices see it.

Three threads, each with a client of its own (a transport is used from the
thread that opened it): one drains the telemetry and keeps each axis's
newest sample, one keeps the newest status (the daemon publishes one a
second), and one steers — commands and recordings, one at a time, so a
recording of seconds never stalls the watching. The devices read the newest
values (plain attributes: one writer, readers see a whole object) and await
the steering through `call`.
"""

import asyncio
import math
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Callable, Dict, List, Optional, TypeVar

import numpy as np

from .. import Client, TransportError, connect, messages

T = TypeVar("T")

#: How long the watching waits for telemetry or a status before it says
#: the daemon is gone.
SILENCE_S = 5.0


@dataclass(frozen=True)
class AxisNow:
    """An axis in the newest telemetry sample."""

    k: int
    r_nm: float
    y_nm: float
    e_nm: float
    on_target: bool
    #: The reference did not change over the newest batch.
    still: bool


NOTHING_YET = AxisNow(-1, math.nan, math.nan, math.nan, False, False)


class Gone(Exception):
    """The daemon (or its bridge) stopped answering: what the watching saw."""


class StageLink:
    """Watches and steers one instance (`piezod.connect`'s arguments)."""

    def __init__(self, instance: str, **how):
        self.instance = instance
        self._how = how
        self._stop = threading.Event()
        self._axes: List[AxisNow] = [NOTHING_YET] * 3
        self._status: Optional[Dict[str, object]] = None
        self._error: Optional[Exception] = None
        self._clock_k = -(2**62)
        self._threads: List[threading.Thread] = []
        self._steer = ThreadPoolExecutor(max_workers=1, thread_name_prefix=f"piezod-steer-{instance}")
        self._client: Optional[Client] = None
        self.run: Dict[str, object] = {}

    def open(self, timeout: float = 10.0) -> Dict[str, object]:
        """Starts the watching, waits for the first sample and status, and
        returns the run's description (blocking: call it off the event loop)."""
        if self._threads:
            return self.run
        for target in (self._watch_telemetry, self._watch_status):
            t = threading.Thread(target=target, name=f"piezod-watch-{self.instance}", daemon=True)
            t.start()
            self._threads.append(t)
        self.run = self._steer.submit(lambda: self._steering().run()).result(timeout)
        deadline = time.monotonic() + timeout
        while self._status is None or self._axes[0].k < 0:
            self.check()
            if time.monotonic() > deadline:
                raise TransportError(f"'{self.instance}': no telemetry and status within {timeout} s")
            time.sleep(0.01)
        return self.run

    def close(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=SILENCE_S + 5)
        self._steer.submit(self._close_steering).result()
        self._steer.shutdown()

    def check(self) -> None:
        """Raises `Gone` once the watching has ended on an error."""
        if self._error is not None:
            raise Gone(f"'{self.instance}': {self._error}") from self._error

    def axis(self, index: int) -> AxisNow:
        return self._axes[index]

    @property
    def status(self) -> Dict[str, object]:
        """The newest status (`Client.status`'s keys)."""
        self.check()
        assert self._status is not None, "open() first"
        return self._status

    async def call(self, work: Callable[[Client], T]) -> T:
        """`work(client)` on the steering thread, awaited."""
        return await asyncio.wrap_future(self._steer.submit(lambda: work(self._steering())))

    def _steering(self) -> Client:
        if self._client is None:
            self._client = connect(self.instance, **self._how)
        return self._client

    def _close_steering(self) -> None:
        if self._client is not None:
            self._client.close()
            self._client = None

    def _watch_telemetry(self) -> None:
        try:
            with connect(self.instance, **self._how) as client:
                while not self._stop.is_set():
                    for batch in client.stream(timeout=SILENCE_S):
                        if len(batch.samples):
                            self._take(batch.samples)
                        if self._stop.is_set():
                            return
                    if not self._stop.is_set():
                        raise TransportError(f"no telemetry for {SILENCE_S} s")
        except Exception as e:  # the transports raise their own types too
            self._error = e

    def _watch_status(self) -> None:
        try:
            with connect(self.instance, **self._how) as client:
                while not self._stop.wait(0.1):
                    self._status = client.status(timeout=SILENCE_S)
        except Exception as e:
            self._error = e

    def clocked_within(self, cycles: int) -> bool:
        """Whether a scan clock drove a line in the newest `cycles` samples."""
        return self._axes[0].k - self._clock_k < cycles

    def _take(self, rows) -> None:
        clocked = np.flatnonzero(rows["lines"])
        if len(clocked):
            self._clock_k = int(rows["k"][clocked[-1]])
        last = rows[-1]
        flags = int(last["flags"])
        for i in range(3):
            axis = rows if i == 0 else rows["more_axes"][:, i - 1]
            r = axis["r_nm"]
            now = axis[-1]
            self._axes[i] = AxisNow(
                k=int(last["k"]),
                r_nm=float(now["r_nm"]),
                y_nm=float(now["y_nm"]),
                e_nm=float(now["e_nm"]),
                on_target=bool(flags & (messages.FLAG_ON_TARGET_X << i)),
                still=bool(r.min() == r.max()),
            )
