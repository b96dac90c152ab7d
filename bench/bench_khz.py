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
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]


def run(tree: Path, out: Path, duration: float) -> dict:
    """One loop test of ``tree``; its loop figures."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    cmd = [sys.executable, "-m", "rov_hil_app", "sil", "--scenario", "circle", "--realtime", "--rate", "1000",
           "--duration", str(duration), "--no-plots", "--out", str(out)]
    subprocess.run(cmd, cwd=tree, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                   timeout=duration * 6 + 120, check=False)
    loop = json.loads((out / "summary.json").read_text())["loop"]
    return {"misses %": loop["deadline_miss_pct"], "skipped": loop["skipped"], "ticks": loop["ticks"],
            "compute p50 ms": 1e3 * loop["compute_p50_s"], "compute p99 ms": 1e3 * loop["compute_p99_s"],
            "longest ms": 1e3 * loop["compute_max_s"]}


def line(name: str, r: dict) -> str:
    return (f"{name:9s} misses {r['misses %']:6.2f} %  skipped {r['skipped']:5.0f}  ticks {r['ticks']:6.0f}  "
            f"compute p50 {r['compute p50 ms']:.3f} p99 {r['compute p99 ms']:.3f} ms  longest {r['longest ms']:6.1f} ms")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", required=True, help="source tree of the earlier commit")
    ap.add_argument("--pairs", type=int, default=4)
    ap.add_argument("--duration", type=float, default=10.0, help="[s] each run")
    a = ap.parse_args()
    trees = {"this": HERE, "baseline": Path(a.baseline).resolve()}
    results: dict[str, list[dict]] = {k: [] for k in trees}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(a.pairs):
            for name in (("this", "baseline") if i % 2 == 0 else ("baseline", "this")):
                r = run(trees[name], Path(tmp) / f"{name}{i}", a.duration)
                results[name].append(r)
                print(line(name, r), flush=True)
    print(f"\nmedians over {a.pairs} runs each ({a.duration:g} s at 1 kHz):")
    for name, rs in results.items():
        print(line(name, {k: statistics.median(r[k] for r in rs) for k in rs[0]}))


if __name__ == "__main__":
    main()
