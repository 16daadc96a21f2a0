#!/usr/bin/env python3
"""Waits for `READY=1` (systemd's notify protocol) on each socket named.

Binds a datagram socket at each path, prints `bound` once they all are (the
caller then starts the processes with NOTIFY_SOCKET set to one of them),
then `ready` once each has received READY=1. After TIMEOUT seconds it
prints which did not, and exits 1. A readiness signal instead of polling a
status until it stops failing: nothing here is tried twice.

usage: await-ready.py TIMEOUT SOCKET...
"""

import select
import socket
import sys
import time


def main() -> int:
    timeout, paths = float(sys.argv[1]), sys.argv[2:]
    sockets = {}
    for path in paths:
        s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        s.bind(path)
        sockets[path] = s
    print("bound", flush=True)
    deadline = time.monotonic() + timeout
    waiting = dict(sockets)
    while waiting:
        left = deadline - time.monotonic()
        readable = select.select(list(waiting.values()), [], [], max(left, 0))[0] if left > 0 else []
        if not readable:
            print("not ready: " + " ".join(sorted(waiting)), flush=True)
            return 1
        for path, s in list(waiting.items()):
            if s in readable and "READY=1" in s.recv(4096).decode(errors="replace").split("\n"):
                del waiting[path]
    print("ready", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
