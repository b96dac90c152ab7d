"""How long can a SCHED_FIFO thread lose its CPU on this host? A probe for the real-time margins.

A thread pinned to one CPU, on SCHED_FIFO where permitted, sleeps 1 ms in a loop for ``--seconds``
and records every gap between its wake-ups, while ``--busy`` processes (started first, on normal
scheduling) keep CPUs busy. Printed: wake-up gap p50 / p99 / max and every gap above 10 ms. On a
bare-metal host the maximum stays at a few milliseconds. On a virtual machine whose host enforces
a CPU quota, all vCPUs busy means the whole VM is descheduled now and then (the gaps are its
quota period), whatever the priority inside it.

Usage::

    python bench/bench_stall_probe.py [--cpu 0] [--busy 2] [--seconds 20]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cpu", type=int, default=0)
    ap.add_argument("--busy", type=int, default=os.cpu_count() or 2, help="spinning processes (default: one per CPU)")
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--priority", type=int, default=50, help="SCHED_FIFO priority of the probe (0: normal)")
    a = ap.parse_args(argv)
    code = f"import time\nend = time.monotonic() + {a.seconds + 5.0}\nwhile time.monotonic() < end:\n    pass\n"
    hogs = [subprocess.Popen([sys.executable, "-c", code]) for _ in range(a.busy)]  # before the probe's priority
    try:
        os.sched_setaffinity(0, {a.cpu})
        sched = "normal scheduling"
        if a.priority:
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(a.priority))
                sched = f"SCHED_FIFO {a.priority}"
            except OSError as exc:
                sched = f"normal scheduling (SCHED_FIFO refused: {exc.strerror})"
        gaps = []
        last = time.monotonic()
        end = last + a.seconds
        while last < end:
            time.sleep(0.001)
            now = time.monotonic()
            gaps.append(now - last)
            last = now
    finally:
        for h in hogs:
            h.kill()
        for h in hogs:
            h.wait(10)
    gaps.sort()
    big = sorted(round(g * 1e3, 1) for g in gaps if g > 0.010)
    print(f"CPU {a.cpu}, {sched}, {a.busy} busy processes, {a.seconds:.0f} s: {len(gaps)} wake-ups, gap p50 "
          f"{1e3 * gaps[len(gaps) // 2]:.2f} ms, p99 {1e3 * gaps[int(0.99 * len(gaps))]:.2f} ms, "
          f"max {1e3 * gaps[-1]:.1f} ms; gaps > 10 ms: {len(big)} {big}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
