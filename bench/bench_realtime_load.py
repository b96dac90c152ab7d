"""Real time on a quiet and on a busy host: the loop test's real-time settings against normal scheduling.

Each run is ``rov-hil sil --realtime`` (station keeping at 200 Hz by default, ``--scenario`` and
``--rate`` otherwise) with the EKF and the flight log, armed from the start, started as a command
(``python -m <package> sil ...``) so that an older checkout of the project can be measured side by
side (``--baseline DIR``: e.g. ``git archive <commit> | tar -x -C DIR``; it runs with its own
defaults). Cells: {quiet host, a busy process on every CPU} (``--loads``) × {this checkout with the
real-time settings ``rov-hil sil`` uses by default (SCHED_FIFO 55 for Zenoh's threads, 50 for the
loop threads, 40 for the flight recorder, memory locked, 0.5 ms interpreter switch interval); this
checkout with normal scheduling (``--fifo-priority 0 --gil-switch-interval 0``; ``--no-normal``
leaves it out); the baseline}. The ``--repeat`` runs of a load go round its cells in turn, the
order reversed every other round, so a drifting host weighs on every cell alike.

Printed per cell: the run with the most misses (deadline misses, lateness and compute p50/p99/max,
sensor publication → command p50/p99, ticks with the estimate degraded, neutral ticks while armed
and, station keeping, the largest distance from the station), then over all its runs the median
and range of the misses, the deadlines skipped (the loop more than a period late) and the longest
tick's compute (a stall of tens of milliseconds shows there); then ratios between cells.

Usage::

    python bench/bench_realtime_load.py [--duration 20] [--repeat 1] [--baseline DIR] [--out DIR]
        [--scenario S] [--rate HZ] [--loads quiet,busy] [--no-normal]

A busy process is ``python3 -c "while True: pass"``, bounded in time and stopped by pid.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from rov_hil.runtime.timeseries import read_csv

HERE = Path(__file__).resolve().parents[1]


def package(repo: Path) -> str:
    """The package whose ``__main__`` is the command line in that checkout."""
    return "rov_hil_app" if (repo / "rov_hil_app").is_dir() else "rov_hil"


def one(repo: Path, out: Path, duration: float, busy: int, seed: int, flags: list[str],
        scenario: str = "station-keeping", rate: float | None = None) -> dict:
    code = f"import time\nend = time.monotonic() + {duration + 120.0}\nwhile time.monotonic() < end:\n    pass\n"
    hogs = [subprocess.Popen([sys.executable, "-c", code]) for _ in range(busy)]
    argv = [sys.executable, "-m", package(repo), "sil", "--realtime", "--scenario", scenario,
            "--duration", str(duration), "--seed", str(seed), "--no-plots", "--out", str(out),
            *(["--rate", str(rate)] if rate else []), *flags]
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
    drift = math.nan
    if scenario == "station-keeping":
        ts = read_csv(out / "timeseries.csv")
        drift = float(np.nanmax(np.sqrt(ts["x"] ** 2 + ts["y"] ** 2 + ts["z"] ** 2)))
    loop, e2e = s["loop"], s["latency"]["sensor_to_command"]
    return {"miss_pct": loop["deadline_miss_pct"], "late": [loop[f"lateness_{q}_s"] for q in ("p50", "p99", "max")],
            "compute": [loop[f"compute_{q}_s"] for q in ("p50", "p99", "max")],
            "skipped": loop.get("skipped", 0),
            "e2e": [e2e.get("p50_s"), e2e.get("p99_s")],
            "degraded": ctl["counters"].get("degraded_ticks", ctl["counters"].get("coasting_ticks", 0)),
            "neutral": ctl["neutral_while_armed"], "drift_m": drift}


def spread(values) -> str:
    """Median and range of one figure over a cell's runs."""
    v = list(values)
    return f"{statistics.median(v):.2f} ({min(v):.2f}–{max(v):.2f})"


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
    ap.add_argument("--scenario", default="station-keeping", choices=("station-keeping", "circle", "point-to-point"))
    ap.add_argument("--rate", type=float, default=None, help="[Hz] control rate (default: the vehicle's, 200)")
    ap.add_argument("--loads", default="quiet,busy", help="comma-separated: quiet, busy (a busy process per CPU)")
    ap.add_argument("--no-normal", action="store_true", help="leave out this checkout with normal scheduling")
    a = ap.parse_args(argv)
    loads = a.loads.split(",")
    if a.repeat < 1 or not set(loads) <= {"quiet", "busy"}:
        ap.error("--repeat must be ≥ 1 and --loads a list of quiet, busy")
    busy_n = os.cpu_count() or 2
    base = Path(a.out) if a.out else Path(tempfile.mkdtemp(prefix="bench_rt_load_"))
    base.mkdir(parents=True, exist_ok=True)
    setups = {"rt settings": (HERE, [])}
    if not a.no_normal:
        setups["normal sched"] = (HERE, ["--fifo-priority", "0", "--gil-switch-interval", "0"])
    if a.baseline:
        setups["baseline"] = (Path(a.baseline).resolve(), [])
    cells: dict = {}
    print(f"{a.duration:.0f} s real-time {a.scenario} at {a.rate or 200:g} Hz, EKF; busy = {busy_n} spinning processes")
    print(f"{'cell':<22} {'misses %':>9} {'late p50/p99/max ms':>21} {'compute p50/p99/max ms':>23} "
          f"{'e2e p50/p99 ms':>15} {'degraded':>8} {'neutral':>7} {'drift cm':>8}")
    for load in loads:
        runs: dict[str, list[dict]] = {name: [] for name in setups}
        for k in range(a.repeat):
            for name in (list(setups) if k % 2 == 0 else list(reversed(setups))):
                repo, flags = setups[name]
                runs[name].append(one(repo, base / f"{load}_{name.replace(' ', '_')}_{k}", a.duration,
                                      busy_n if load == "busy" else 0, a.seed + k, flags, a.scenario, a.rate))
        for name, rs in runs.items():
            r = max(rs, key=lambda x: x["miss_pct"])
            cells[(load, name)] = r
            late = "/".join(f"{1e3 * v:.2f}" for v in r["late"])
            comp = "/".join(f"{1e3 * v:.2f}" for v in r["compute"])
            e2e = "/".join("n/a" if v is None else f"{1e3 * v:.2f}" for v in r["e2e"])
            print(f"{load + ', ' + name:<22} {r['miss_pct']:>9.3f} {late:>21} {comp:>23} {e2e:>15} "
                  f"{r['degraded']:>8d} {r['neutral']:>7d} {100 * r['drift_m']:>8.2f}")
            print(f"{'':<22} over {len(rs)} runs: misses {spread(x['miss_pct'] for x in rs)} %, skipped "
                  f"{spread(x['skipped'] for x in rs)}, longest tick {spread(1e3 * x['compute'][2] for x in rs)} ms")
    for name in (setups if set(loads) == {"quiet", "busy"} else ()):
        q, b = cells[("quiet", name)], cells[("busy", name)]
        print(f"busy/quiet, {name}: misses {ratio(b['miss_pct'], q['miss_pct'])}, "
              f"lateness p99 {ratio(b['late'][1], q['late'][1])}")
    for other in [n for n in setups if n != "rt settings"]:
        for load in loads:
            r, n = cells[(load, "rt settings")], cells[(load, other)]
            print(f"rt settings/{other}, {load}: misses {ratio(r['miss_pct'], n['miss_pct'])}, "
                  f"lateness p99 {ratio(r['late'][1], n['late'][1])}, e2e p99 {ratio(r['e2e'][1], n['e2e'][1])}")
    print(f"runs kept in {base}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
