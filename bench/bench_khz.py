"""The 1 kHz real-time loop test, this tree against an earlier one, runs alternated.

Run:  python bench/bench_khz.py --baseline DIR [--pairs 4] [--duration 10]

Each run is ``rov-hil sil --scenario circle --realtime --rate 1000`` (EKF, the flight log on, both
processes pinned and at SCHED_FIFO where permitted), as a child process of the tree's own code
(``DIR`` is a source tree of an earlier commit, e.g. ``git archive <commit> | tar -x -C DIR``).
Per run: the deadline misses, the deadlines skipped (the loop more than a period late), compute
p50 / p99 and the longest tick's compute, from the run's ``summary.json``; then the medians of each
tree. A stall of tens of milliseconds shows as a long longest tick and many skipped deadlines.
Runs of one tree vary with the host; compare medians over several pairs, on a quiet machine.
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

HERE = Path(__file__).resolve().parents[1]


def _ms(x) -> float:
    return math.nan if x is None else 1e3 * x


def run(tree: Path, out: Path, duration: float) -> dict | None:
    """One loop test of ``tree``; its loop figures, or None (said why) if it wrote no summary.

    A run past its bound gets SIGTERM, on which the launcher stops the nodes it started."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    cmd = [sys.executable, "-m", "rov_hil_app", "sil", "--scenario", "circle", "--realtime", "--rate", "1000",
           "--duration", str(duration), "--no-plots", "--out", str(out / "run")]
    out.mkdir(parents=True)
    with open(out / "sil.log", "w") as log:
        child = subprocess.Popen(cmd, cwd=tree, env=env, stdout=log, stderr=subprocess.STDOUT)
        try:
            child.wait(timeout=duration * 6 + 120)
        except subprocess.TimeoutExpired:
            child.terminate()
            child.wait(timeout=30)
    summary = out / "run" / "summary.json"
    if not summary.exists():
        tail = (out / "sil.log").read_text().splitlines()[-5:]
        print(f"{tree}: no summary (exit {child.returncode}): " + " | ".join(tail), flush=True)
        return None
    loop = json.loads(summary.read_text())["loop"]
    return {"misses %": loop["deadline_miss_pct"], "skipped": loop["skipped"], "ticks": loop["ticks"],
            "compute p50 ms": _ms(loop["compute_p50_s"]), "compute p99 ms": _ms(loop["compute_p99_s"]),
            "longest ms": _ms(loop["compute_max_s"])}


def line(name: str, r: dict) -> str:
    """One run's (or the medians') figures on one line."""
    return (f"{name:9s} misses {r['misses %']:6.2f} %  skipped {r['skipped']:5.0f}  ticks {r['ticks']:6.0f}  "
            f"compute p50 {r['compute p50 ms']:.3f} p99 {r['compute p99 ms']:.3f} ms  "
            f"longest {r['longest ms']:6.1f} ms")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", required=True, help="source tree of the earlier commit")
    ap.add_argument("--pairs", type=int, default=4)
    ap.add_argument("--duration", type=float, default=10.0, help="[s] each run")
    ap.add_argument("--keep", default=None, help="keep the runs (summaries, logs) in this folder")
    a = ap.parse_args()
    if a.pairs < 1 or not a.duration > 0:
        ap.error("--pairs must be ≥ 1 and --duration > 0")
    trees = {"this": HERE, "baseline": Path(a.baseline).resolve()}
    results: dict[str, list[dict]] = {k: [] for k in trees}
    with tempfile.TemporaryDirectory() as tmp:
        where = Path(a.keep) if a.keep else Path(tmp)
        for i in range(a.pairs):
            for name in (("this", "baseline") if i % 2 == 0 else ("baseline", "this")):
                r = run(trees[name], where / f"{name}{i}", a.duration)
                if r is not None:
                    results[name].append(r)
                    print(line(name, r), flush=True)
    print(f"\nmedians ({a.duration:g} s at 1 kHz):")
    for name, rs in results.items():
        if rs:
            print(line(f"{name}", {k: statistics.median(r[k] for r in rs) for k in rs[0]}) + f"  ({len(rs)} runs)")


if __name__ == "__main__":
    main()
