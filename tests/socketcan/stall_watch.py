"""A witness of whole-machine stalls: ``python -I -S stall_watch.py LOG [PRIORITY]``.

The socketcan tier's nodes run in a QEMU/TCG VM on a machine that is itself a virtual
machine. Now and then the VM, or the host under it, stands still for 100-220 ms of wall
time (measured on the project's 2-core machine: a host-side sleeper saw the same 184 ms gap
as one inside the VM; the host's /proc/stat counts steal time). A node that stands still
that long misses its periods and trips, as it must on a real chair. This process tells such
a stall apart from a node that is slow by itself: it runs at a SCHED_FIFO priority above
the nodes', so nothing inside the VM delays its wake-ups, sleeps 5 ms at a time, and writes
one line per wake-up that came late by more than ``MIN_GAP_S``::

    <CLOCK_REALTIME at the wake-up, s> <time since the previous wake-up, s>

CLOCK_REALTIME, because candump stamps frames with it. Only the standard library (``-I -S``:
it starts in about a second even under TCG), about 1 % of a vCPU.
"""

from __future__ import annotations

import os
import signal
import sys
import time

SLEEP_S = 0.005
MIN_GAP_S = 0.030


def main(argv: list[str]) -> int:
    path = argv[0]
    prio = int(argv[1]) if len(argv) > 1 else 30
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
        policy = f"SCHED_FIFO {prio}"
    except OSError as e:  # not root: still a witness, a weaker one
        policy = f"SCHED_OTHER ({e.strerror})"
    stop = False

    def on_term(_sig: int, _frame: object) -> None:
        nonlocal stop
        stop = True

    signal.signal(signal.SIGTERM, on_term)
    with open(path, "w", buffering=1) as out:
        out.write(f"# stall witness, pid {os.getpid()}, {policy}, lines: wake-up gap\n")
        last = time.monotonic()
        while not stop:
            time.sleep(SLEEP_S)
            now = time.monotonic()
            if now - last > MIN_GAP_S:
                out.write(f"{time.time():.6f} {now - last:.6f}\n")
            last = now
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
