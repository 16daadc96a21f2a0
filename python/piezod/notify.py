"""Readiness of a piezod or piezod-bridge you start yourself: systemd's
notify protocol on a socket of your own. Each says READY=1 when it serves
(piezod when its loop runs and its status says so, the bridge when every
`--instance` is attached). Waited for, not polled: nothing is asked of them
before, and nothing twice.

    ready = ReadySocket("/tmp/piezod.notify")
    subprocess.Popen(["piezod", "run", ...], env=ready.env())
    ready.wait("piezod", seconds=30)

From a shell (`.ci/run` does): `python -m piezod.notify TIMEOUT SOCKET...`
binds each path, prints `bound`, and once each has said READY=1 prints
`ready` (exit 0); after TIMEOUT seconds it prints `not ready:` and the
paths still waiting (exit 1).
"""

import os
import select
import socket
import sys
import time
from typing import Sequence

__all__ = ["ReadySocket", "wait_all"]


class ReadySocket:
    """A datagram socket bound at `path`, for NOTIFY_SOCKET."""

    def __init__(self, path: str):
        self.path = path
        self.socket = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.socket.bind(path)

    def env(self) -> dict:
        """The environment to start the process with."""
        return {**os.environ, "NOTIFY_SOCKET": self.path}

    def wait(self, what: str, seconds: float = 30.0) -> None:
        """Until READY=1; `RuntimeError` naming `what` after `seconds`."""
        if wait_all([self], seconds):
            raise RuntimeError(f"{what}: no READY=1 within {seconds} s")


def _says_ready(datagram: bytes) -> bool:
    return b"READY=1" in datagram.split(b"\n")


def wait_all(sockets: Sequence[ReadySocket], seconds: float) -> list:
    """Waits until each socket has received READY=1, at most `seconds`, and
    closes them; returns those still waiting (empty: all ready)."""
    deadline = time.monotonic() + seconds
    waiting = list(sockets)
    try:
        while waiting:
            left = deadline - time.monotonic()
            if left <= 0:
                break
            readable = select.select([r.socket for r in waiting], [], [], left)[0]
            for r in [r for r in waiting if r.socket in readable]:
                if _says_ready(r.socket.recv(4096)):
                    waiting.remove(r)
        return waiting
    finally:
        for r in sockets:
            r.socket.close()


def main(argv: Sequence[str]) -> int:
    timeout, paths = float(argv[0]), argv[1:]
    sockets = [ReadySocket(p) for p in paths]
    print("bound", flush=True)
    waiting = wait_all(sockets, timeout)
    if waiting:
        print("not ready: " + " ".join(sorted(r.path for r in waiting)), flush=True)
        return 1
    print("ready", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
