"""The flight recorder, measured: its writer's throughput and per-tick cost, and what the log adds to `rov-hil sim`.

1. **Writer**: the ticks of one `rov-hil sim --scenario circle` loop (captured once, in this
   process, then handed to each side through a pickle file) written by the ``FlightRecorder`` of
   this tree and of a baseline tree (``--baseline DIR``, in a child process with that tree first
   on the path), alternating. The queue holds every tick, so the writer thread runs flat out:
   ticks/s from the first ``record_tick`` to the end of ``close()``, the writer thread's CPU time
   per tick, and p50/p99 of one tick's ``_write_tick`` (wall time). This tree's recorder is
   measured twice: as a real-time loop has it (the writer yields after every tick) and lossless,
   as `rov-hil sim` has it (the writer takes what is queued in bursts).
2. **Sim**: `rov-hil sim --scenario circle --no-plots` as child processes of both trees, without
   and with the flight log, alternating: the loop's wall time (``wall_time_s`` of summary.json),
   the whole process's wall time, and the log's ticks written and dropped.

Usage::

    git archive <baseline commit> | tar -x -C DIR
    python bench/bench_recorder.py --baseline DIR [--repeat 3] [--duration 60]

Trees whose `rov-hil sim` writes the log by default take ``--no-flight-log`` for none, older ones
write it only with ``--flight-log``: the script asks each tree in its own spelling.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import pickle
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent.parent
EPOCH_NS = 1_765_000_000_000_000_000


class Capture:
    """Stands in for the flight recorder of a run: keeps what the loop hands it."""

    path = None
    written = dropped = flushes = unfit = 0
    flush_period = 0.5
    realtime_report = None

    def __init__(self):
        self.ticks: list = []

    def record_tick(self, t, output, *, loop=None, truth=None, dropped=None) -> bool:
        self.ticks.append((t, output, loop, truth, None if dropped is None else dict(dropped)))
        return True

    def close(self) -> None:
        pass

    def live_report(self):
        return None


def capture_ticks(duration: float) -> list:
    """The ticks one in-process circle hands its flight recorder."""
    from rov_hil_app.jobs import simulate

    cap = Capture()
    run = simulate.run_in_process

    def with_capture(*args, **kw):
        kw["recorder"] = cap
        return run(*args, **kw)

    simulate.run_in_process = with_capture
    try:
        simulate.run_simulation(simulate.SimOptions(scenario="circle", duration=duration))
    finally:
        simulate.run_in_process = run
    return cap.ticks


def measure_writer(ticks: list, path: Path, lossless: bool = False) -> dict:
    """Write ``ticks`` with the FlightRecorder importable here; the queue holds them all."""
    from rov_hil.runtime.recorder import FlightRecorder

    per_tick: list[float] = []
    cpu: dict = {}

    class Timed(FlightRecorder):
        def _write_tick(self, item):
            w0 = time.perf_counter()
            super()._write_tick(item)
            per_tick.append(time.perf_counter() - w0)

        def _run(self):
            super()._run()
            cpu["writer"] = time.thread_time()

    rec = Timed(path, queue_size=len(ticks) + 1, wall_clock=itertools.count(EPOCH_NS, 5_000_000).__next__,
                metadata={"vehicle": "bench"}, **({"lossless": True} if lossless else {}))
    t0 = time.perf_counter()
    for t, out, loop, truth, dropped in ticks:
        rec.record_tick(t, out, loop=loop, truth=truth, dropped=dropped)
    rec.close(timeout=600.0)  # the previous close() gives up after 10 s, less than a loaded host needs
    wall = time.perf_counter() - t0
    q = statistics.quantiles(per_tick, n=100)
    return {"ticks": len(ticks), "written": rec.written, "dropped": rec.dropped, "ticks_per_s": len(ticks) / wall,
            "cpu_us_per_tick": 1e6 * cpu["writer"] / len(ticks), "p50_us": 1e6 * q[49], "p99_us": 1e6 * q[98],
            "bytes": path.stat().st_size, "module": sys.modules[FlightRecorder.__module__].__file__}


def child_writer(pickled: str, out: str, lossless: str) -> None:
    with open(pickled, "rb") as f:
        ticks = pickle.load(f)
    Path(out).write_text(json.dumps(measure_writer(ticks, Path(out).with_suffix(".mcap"), lossless == "1")))


def in_tree(tree: Path, args: list[str], **kw) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(tree))
    return subprocess.run([sys.executable, *args], env=env, cwd=tree, capture_output=True, text=True,
                          timeout=kw.pop("timeout", 900), **kw)


def writer_in_tree(tree: Path, pickled: Path, work: Path, tag: str, lossless: bool) -> dict:
    out = work / f"writer_{tag}.json"
    p = in_tree(tree, [str(Path(__file__).resolve()), "--child-writer", str(pickled), str(out), str(int(lossless))])
    if p.returncode != 0:
        raise RuntimeError(f"writer child of {tree} failed: {p.stderr[-2000:]}")
    return json.loads(out.read_text())


def sim_in_tree(tree: Path, work: Path, tag: str, log_flag: list[str], duration: float) -> dict:
    out = work / f"sim_{tag}"
    t0 = time.perf_counter()
    p = in_tree(tree, ["-m", "rov_hil_app", "--no-progress", "sim", "--scenario", "circle", "--duration",
                       repr(duration), "--no-plots", "--out", str(out), *log_flag])
    wall = time.perf_counter() - t0
    if p.returncode not in (0, 1):
        raise RuntimeError(f"sim of {tree} failed: {p.stderr[-2000:]}")
    s = json.loads((out / "summary.json").read_text())
    fl = s["loop"].get("flight_log") or {}
    return {"process_s": wall, "loop_s": s["wall_time_s"], "ticks": s["ticks"], "written": fl.get("written"),
            "dropped": fl.get("dropped"), "log_bytes": (out / "flight.mcap").stat().st_size
            if (out / "flight.mcap").exists() else 0}


def log_flags(tree: Path) -> tuple[list[str], list[str]]:
    """How ``rov-hil sim`` of ``tree`` is asked for no log and for its log: trees that write it by
    default have ``--no-flight-log``, older ones write it only with ``--flight-log``."""
    p = in_tree(tree, ["-m", "rov_hil_app", "sim", "--help"], timeout=120)
    return (["--no-flight-log"], []) if "--no-flight-log" in p.stdout else ([], ["--flight-log"])


def med(rows: list[dict], key: str) -> float:
    return statistics.median(r[key] for r in rows)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--baseline", type=Path, help="a tree of the previous code (git archive of a commit)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--duration", type=float, default=60.0, help="[s] simulated circle")
    ap.add_argument("--skip-sim", action="store_true", help="the writer only")
    ap.add_argument("--child-writer", nargs=3, metavar=("PICKLE", "OUT", "LOSSLESS"), help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child_writer:
        child_writer(*a.child_writer)
        return 0
    trees = {"this tree": HERE} | ({"baseline": a.baseline.resolve()} if a.baseline else {})
    with tempfile.TemporaryDirectory(prefix="bench-recorder-") as tmp:
        work = Path(tmp)
        ticks = capture_ticks(a.duration)
        pickled = work / "ticks.pkl"
        with open(pickled, "wb") as f:
            pickle.dump(ticks, f)
        print(f"writer: {len(ticks)} ticks of a {a.duration:g} s circle, {a.repeat} runs per tree, alternating")
        sides = [("this tree", HERE, False), ("lossless", HERE, True)] + (
            [("baseline", a.baseline.resolve(), False)] if a.baseline else [])
        writer: dict[str, list] = {name: [] for name, _, _ in sides}
        for r in range(a.repeat):
            for name, tree, lossless in (reversed(sides) if r % 2 else sides):
                writer[name].append(writer_in_tree(tree, pickled, work, f"{r}_{name[0]}", lossless))
        print(f"{'tree':10s} {'ticks/s':>9s} {'CPU µs/tick':>12s} {'p50 µs':>8s} {'p99 µs':>8s} {'dropped':>8s} {'MB':>6s}  runs (ticks/s)")
        for name, rows in writer.items():
            print(f"{name:10s} {med(rows, 'ticks_per_s'):9.0f} {med(rows, 'cpu_us_per_tick'):12.1f} "
                  f"{med(rows, 'p50_us'):8.1f} {med(rows, 'p99_us'):8.1f} {max(r['dropped'] for r in rows):8d} "
                  f"{med(rows, 'bytes') / 1e6:6.1f}  " + ", ".join(f"{r['ticks_per_s']:.0f}" for r in rows))
        if a.baseline:
            b = writer["baseline"]
            for name in ("this tree", "lossless"):
                n = writer[name]
                print(f"{name} / baseline: throughput {med(n, 'ticks_per_s') / med(b, 'ticks_per_s'):.2f}x, "
                      f"CPU per tick {med(b, 'cpu_us_per_tick') / med(n, 'cpu_us_per_tick'):.2f}x less")
        if a.skip_sim:
            return 0
        flags = {name: log_flags(tree) for name, tree in trees.items()}
        sims: dict[tuple, list] = {}
        for r in range(a.repeat):
            for name, tree in (reversed(list(trees.items())) if r % 2 else trees.items()):
                for with_log, flag in ((False, flags[name][0]), (True, flags[name][1])):
                    sims.setdefault((name, with_log), []).append(
                        sim_in_tree(tree, work, f"{r}_{name[0]}_{int(with_log)}", flag, a.duration))
        print(f"\nsim: rov-hil sim --scenario circle --duration {a.duration:g} --no-plots, {a.repeat} runs each, alternating")
        print(f"{'tree':10s} {'log':4s} {'loop s':>7s} {'process s':>10s} {'written':>8s} {'dropped':>8s}  runs (loop s)")
        for (name, with_log), rows in sims.items():
            print(f"{name:10s} {'yes' if with_log else 'no':4s} {med(rows, 'loop_s'):7.2f} {med(rows, 'process_s'):10.2f} "
                  f"{str(rows[0]['written']):>8s} {str(max((r['dropped'] or 0) for r in rows)):>8s}  "
                  + ", ".join(f"{r['loop_s']:.2f}" for r in rows))
        for name in trees:
            off, on = sims[(name, False)], sims[(name, True)]
            print(f"{name}: the log adds {100 * (med(on, 'loop_s') / med(off, 'loop_s') - 1):.0f} % to the loop, "
                  f"{100 * (med(on, 'process_s') / med(off, 'process_s') - 1):.0f} % to the process")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
