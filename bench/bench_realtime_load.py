"""Real time on a quiet and on a busy host: the loop test's real-time settings against normal scheduling.

Each run is ``rov-hil sil --realtime`` station keeping at 200 Hz with the EKF, armed from the start,
started as a command (``python -m <package> sil ...``) so that an older checkout of the project can be
measured side by side (``--baseline DIR``: e.g. a ``git worktree`` of the previous commit; it runs
with its own defaults). Cells: {quiet host, a busy process on every CPU} × {this checkout with the
real-time settings ``rov-hil sil`` uses by default (SCHED_FIFO 55 for Zenoh's threads, 50 for the
loop threads, 40 for the flight recorder, memory locked, 0.5 ms interpreter switch interval); this
checkout with normal scheduling (``--fifo-priority 0 --gil-switch-interval 0``); the baseline}.

Printed per cell (the run with the most misses of ``--repeat``): deadline misses, lateness and
compute p50/p99/max, sensor publication → command p50/p99, ticks with the estimate degraded,
neutral ticks while armed and the largest distance from the station; then ratios between cells.

Usage::

    python bench/bench_realtime_load.py [--duration 20] [--repeat 1] [--baseline DIR] [--out DIR]

A busy process is ``python3 -c "while True: pass"``, bounded in time and stopped by pid.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parents[1]


def package(repo: Path) -> str:
    """The package whose ``__main__`` is the command line in that checkout."""
    return "rov_hil_app" if (repo / "rov_hil_app").is_dir() else "rov_hil"


def one(repo: Path, out: Path, duration: float, busy: int, seed: int, flags: list[str]) -> dict:
    code = f"import time\nend = time.monotonic() + {duration + 120.0}\nwhile time.monotonic() < end:\n    pass\n"
    hogs = [subprocess.Popen([sys.executable, "-c", code]) for _ in range(busy)]
    argv = [sys.executable, "-m", package(repo), "sil", "--realtime", "--scenario", "station-keeping",
            "--duration", str(duration), "--seed", str(seed), "--no-plots", "--out", str(out), *flags]
    env = {**os.environ, "PYTHONPATH": str(repo)}
    try:
        run = subprocess.run(argv, cwd=repo, env=env, capture_output=True, text=True, timeout=duration + 180.0)
    finally:
        for h in hogs:
            h.kill()
        for h in hogs:
            h.wait(10)
    if run.returncode not in (0, 1):  # 1: an acceptance check failed, which the summary reports
        raise RuntimeError(f"{' '.join(argv)} failed:\n{run.stdout[-2000:]}\n{run.stderr[-2000:]}")
    s = json.loads((out / "summary.json").read_text())
    ctl = json.loads((out / "control_summary.json").read_text())["report"]
    ts = {}
    with open(out / "timeseries.csv") as f:
        header = f.readline().strip().split(",")
        rows = np.array([[float(v) if v else math.nan for v in line.strip().split(",")] for line in f])
    for i, c in enumerate(header):
        ts[c] = rows[:, i]
    loop, e2e = s["loop"], s["latency"]["sensor_to_command"]
    return {"miss_pct": loop["deadline_miss_pct"], "late": [loop[f"lateness_{q}_s"] for q in ("p50", "p99", "max")],
            "compute": [loop[f"compute_{q}_s"] for q in ("p50", "p99", "max")],
            "e2e": [e2e.get("p50_s"), e2e.get("p99_s")],
            "degraded": ctl["counters"].get("degraded_ticks", ctl["counters"].get("coasting_ticks", 0)),
            "neutral": ctl["neutral_while_armed"],
            "drift_m": float(np.nanmax(np.sqrt(ts["x"] ** 2 + ts["y"] ** 2 + ts["z"] ** 2)))}


def ratio(x, y) -> str:
    if y == 0:
        return "n/a (both 0)" if x == 0 else "inf"
    return f"×{x / y:.3f}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0, help="[s] each run")
    ap.add_argument("--repeat", type=int, default=1, help="runs per cell (the worst miss percentage is shown)")
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--baseline", default=None, help="another checkout of the project (e.g. a git worktree)")
    ap.add_argument("--out", default=None, help="keep the runs here (default: a temporary folder)")
    a = ap.parse_args(argv)
    busy_n = os.cpu_count() or 2
    base = Path(a.out) if a.out else Path(tempfile.mkdtemp(prefix="bench_rt_load_"))
    base.mkdir(parents=True, exist_ok=True)
    setups = {"rt settings": (HERE, []), "normal sched": (HERE, ["--fifo-priority", "0", "--gil-switch-interval", "0"])}
    if a.baseline:
        setups["baseline"] = (Path(a.baseline).resolve(), [])
    cells: dict = {}
    print(f"{a.duration:.0f} s real-time station keeping at 200 Hz, EKF; busy = {busy_n} spinning processes")
    print(f"{'cell':<22} {'misses %':>9} {'late p50/p99/max ms':>21} {'compute p50/p99/max ms':>23} "
          f"{'e2e p50/p99 ms':>15} {'degraded':>8} {'neutral':>7} {'drift cm':>8}")
    for load in ("quiet", "busy"):
        for name, (repo, flags) in setups.items():
            runs = [one(repo, base / f"{load}_{name.replace(' ', '_')}_{k}", a.duration,
                        busy_n if load == "busy" else 0, a.seed + k, flags) for k in range(a.repeat)]
            r = max(runs, key=lambda x: x["miss_pct"])
            cells[(load, name)] = r
            late = "/".join(f"{1e3 * v:.2f}" for v in r["late"])
            comp = "/".join(f"{1e3 * v:.2f}" for v in r["compute"])
            e2e = "/".join("n/a" if v is None else f"{1e3 * v:.2f}" for v in r["e2e"])
            print(f"{load + ', ' + name:<22} {r['miss_pct']:>9.3f} {late:>21} {comp:>23} {e2e:>15} "
                  f"{r['degraded']:>8d} {r['neutral']:>7d} {100 * r['drift_m']:>8.2f}")
    for name in setups:
        q, b = cells[("quiet", name)], cells[("busy", name)]
        print(f"busy/quiet, {name}: misses {ratio(b['miss_pct'], q['miss_pct'])}, "
              f"lateness p99 {ratio(b['late'][1], q['late'][1])}")
    for other in [n for n in setups if n != "rt settings"]:
        for load in ("quiet", "busy"):
            r, n = cells[(load, "rt settings")], cells[(load, other)]
            print(f"rt settings/{other}, {load}: misses {ratio(r['miss_pct'], n['miss_pct'])}, "
                  f"lateness p99 {ratio(r['late'][1], n['late'][1])}, e2e p99 {ratio(r['e2e'][1], n['e2e'][1])}")
    print(f"runs kept in {base}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
