"""What a pause between ticks does to the control core's compute: the same ticks, warm and cold.

Run:  python bench/bench_cold_tick.py [--duration 10] [--repeat 2]

The in-process 10 s circle (``rov-hil sim``'s loop, EKF, no flight log), with a pause after every
``ControlCore.update``: none (the lockstep simulation: ticks back to back), or 0.5, 1 or 4 ms, slept
(as a real-time loop sleeps to its next deadline) or busy-waited. Per setting: p50 / p99 of the
update's wall time over the run's ticks after the first second, and the ratio of the p50 to the
back-to-back one. The core does the same work in every setting (lockstep time: the pause changes
no number); only what the caches and the CPU hold when a tick starts differs. It tells how far a
real-time loop's compute sits above what the lockstep benchmarks measure.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from rov_hil.runtime import core as core_module
from rov_hil_app.jobs.simulate import SimOptions, run_simulation


def updates_us(duration: float, pause: float, spin: bool) -> np.ndarray:
    """[µs] the update's wall time of every tick after the first second."""
    times: list[float] = []
    update = core_module.ControlCore.update

    def timed(self, t, dt, inputs):
        t0 = time.perf_counter()
        out = update(self, t, dt, inputs)
        times.append(time.perf_counter() - t0)
        if pause > 0 and spin:
            end = time.perf_counter() + pause
            while time.perf_counter() < end:
                pass
        elif pause > 0:
            time.sleep(pause)
        return out

    core_module.ControlCore.update = timed  # type: ignore[method-assign]
    try:
        run_simulation(SimOptions(scenario="circle", duration=duration, seed=0))
    finally:
        core_module.ControlCore.update = update  # type: ignore[method-assign]
    return np.array(times[200:]) * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0, help="[s] simulated time of each run")
    ap.add_argument("--repeat", type=int, default=2, help="rounds over all settings (alternated)")
    a = ap.parse_args()
    settings = [(0.0, False)] + [(p, s) for p in (0.0005, 0.001, 0.004) for s in (False, True)]
    runs: dict[tuple, list[np.ndarray]] = {k: [] for k in settings}
    run_simulation(SimOptions(scenario="circle", duration=1.0, seed=0))  # kernels loaded
    for _ in range(a.repeat):
        for k in settings:
            runs[k].append(updates_us(a.duration, *k))
    base = float(np.median(np.concatenate(runs[(0.0, False)])))
    print(f"ControlCore.update, {a.duration:g} s circle, {a.repeat} runs per setting:")
    for (pause, spin), rs in runs.items():
        x = np.concatenate(rs)
        what = "back to back" if pause == 0 else f"{pause * 1e3:g} ms {'busy-waited' if spin else 'slept'}"
        print(f"  {what:22s} p50 {np.median(x):6.0f} µs  p99 {np.percentile(x, 99):6.0f} µs  "
              f"p50 ratio {np.median(x) / base:4.2f}")


if __name__ == "__main__":
    main()
