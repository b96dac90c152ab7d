"""Real time on a quiet and on a busy host: the loop test's real-time settings against normal scheduling.

Each run is ``rov-hil sil --realtime`` station keeping at 200 Hz with the EKF, armed from the start
(:func:`rov_hil_app.jobs.sil.run_sil`), in four cells: {quiet host, a busy process on every CPU} ×
{the real-time settings ``rov-hil sil`` uses by default (SCHED_FIFO 55 for Zenoh's threads, 50 for
the loop threads, 40 for the flight recorder, memory locked, 0.5 ms interpreter switch interval),
normal scheduling as before (``fifo_priority=None``, the interpreter's 5 ms switch interval)}. Printed per
cell: deadline misses, lateness and compute p50/p99/max, ticks with the estimate degraded, neutral
ticks while armed and the largest distance from the station; then the busy/quiet and
settings/normal ratios of the miss percentage and of the lateness p99.

Usage::

    python bench/bench_realtime_load.py [--duration 20] [--repeat 1] [--out DIR]

A busy process is ``python3 -c "while True: pass"``, bounded by the run and stopped by pid.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from rov_hil_app.jobs.sil import SilOptions, run_sil
from rov_hil.runtime.timeseries import read_csv

SETTINGS = {
    "rt settings": {},
    "normal sched": {"fifo_priority": None, "gil_switch_interval": 0.0},
}


def one(out: Path, duration: float, busy: int, seed: int, **kw) -> dict:
    code = f"import time\nend = time.monotonic() + {duration + 90.0}\nwhile time.monotonic() < end:\n    pass\n"
    hogs = [subprocess.Popen([sys.executable, "-c", code]) for _ in range(busy)]
    try:
        s = run_sil(SilOptions(scenario="station-keeping", duration=duration, seed=seed, realtime=True, **kw), out)
    finally:
        for h in hogs:
            h.kill()
        for h in hogs:
            h.wait(10)
    ts = read_csv(out / "timeseries.csv")
    loop = s["loop"]
    drift = float(np.max(np.sqrt(ts["x"] ** 2 + ts["y"] ** 2 + ts["z"] ** 2)))
    reports = [*s["process_settings"].values(), *s["realtime_settings"].values(), s["recorder_settings"]]
    refused = [x for r in reports if r for x in r["refused"]]
    return {"miss_pct": loop["deadline_miss_pct"], "late": [loop[f"lateness_{q}_s"] for q in ("p50", "p99", "max")],
            "compute": [loop[f"compute_{q}_s"] for q in ("p50", "p99", "max")],
            "degraded": s["counters"]["degraded_ticks"], "neutral": s["neutral_while_armed"], "drift_m": drift,
            "refused": refused}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0, help="[s] each run")
    ap.add_argument("--repeat", type=int, default=1, help="runs per cell (the worst miss percentage is shown)")
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--out", default=None, help="keep the runs here (default: a temporary folder)")
    a = ap.parse_args(argv)
    busy_n = os.cpu_count() or 2
    base = Path(a.out) if a.out else Path(tempfile.mkdtemp(prefix="bench_rt_load_"))
    cells: dict = {}
    print(f"{a.duration:.0f} s real-time station keeping at 200 Hz, EKF; busy = {busy_n} spinning processes")
    print(f"{'cell':<28} {'misses %':>9} {'late p50/p99/max ms':>22} {'compute p50/p99/max ms':>24} "
          f"{'degraded':>8} {'neutral':>7} {'drift cm':>8}")
    for load in ("quiet", "busy"):
        for name, kw in SETTINGS.items():
            runs = [one(base / f"{load}_{name.replace(' ', '_')}_{k}", a.duration, busy_n if load == "busy" else 0,
                        a.seed + k, **kw) for k in range(a.repeat)]
            r = max(runs, key=lambda x: x["miss_pct"])
            cells[(load, name)] = r
            late = "/".join(f"{1e3 * v:.2f}" for v in r["late"])
            comp = "/".join(f"{1e3 * v:.2f}" for v in r["compute"])
            print(f"{load + ', ' + name:<28} {r['miss_pct']:>9.3f} {late:>22} {comp:>24} {r['degraded']:>8d} "
                  f"{r['neutral']:>7d} {100 * r['drift_m']:>8.2f}" + (f"  REFUSED {r['refused']}" if r["refused"] else ""))

    def ratio(x, y):
        return float("inf") if y == 0 else x / y

    for name in SETTINGS:
        q, b = cells[("quiet", name)], cells[("busy", name)]
        print(f"busy/quiet, {name}: misses ×{ratio(b['miss_pct'], q['miss_pct']):.2f}, "
              f"lateness p99 ×{ratio(b['late'][1], q['late'][1]):.2f}")
    for load in ("quiet", "busy"):
        r, n = cells[(load, "rt settings")], cells[(load, "normal sched")]
        print(f"rt settings/normal sched, {load}: misses ×{ratio(r['miss_pct'], n['miss_pct']):.3f}, "
              f"lateness p99 ×{ratio(r['late'][1], n['late'][1]):.3f}")
    print(f"runs kept in {base}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
