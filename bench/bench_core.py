"""Benchmarks of the core: ASMC + allocation step, plant RK4 step, in-process real-time factor.

Run:  python bench/bench_core.py [--quick]

Prints p50 / p99 / max per step and the ratio to each target (ratio < 1 meets it), twice: wall time
(time.perf_counter_ns, includes being preempted by other processes on a shared machine) and the
thread's CPU time (time.thread_time_ns, the cost of the step itself). The states are taken from a
real closed-loop circle run.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from rov_hil.allocation.allocator import Allocator
from rov_hil.allocation.effectiveness import effectiveness_matrix
from rov_hil.config import load_vehicle
from rov_hil.control.factory import make_controller
from rov_hil.control.reference import make_reference
from rov_hil_app.jobs.simulate import SimOptions, run_simulation
from rov_hil_app.hardware import load_backend

TARGETS_US = {"asmc+allocation step": 150.0, "plant RK4 step": 60.0}
TARGET_RTF = 10.0


def pct(x, q):
    return float(np.percentile(np.asarray(x), q))


def report(name, samples):
    wall, cpu = (np.asarray(x) / 1000.0 for x in zip(*samples))
    tgt = TARGETS_US.get(name)
    for label, us in (("wall", wall), ("cpu ", cpu)):
        p50, p99 = pct(us, 50), pct(us, 99)
        extra = f"   target p99 ≤ {tgt:.0f} µs → ratio {p99 / tgt:.2f}" if tgt else ""
        print(f"{name:22s} {label} n={len(us):6d}  p50 {p50:7.1f} µs  p99 {p99:7.1f} µs  max {us.max():8.1f} µs{extra}")


def timed(fn):
    """(wall ns, thread CPU ns) of one call."""
    w0, c0 = time.perf_counter_ns(), time.thread_time_ns()
    fn()
    return time.perf_counter_ns() - w0, time.thread_time_ns() - c0


def bench_controller(n: int):
    v = load_vehicle()
    run = run_simulation(SimOptions(scenario="circle", duration=n / 200.0, seed=0))
    ts = run.timeseries.frame()
    states = np.column_stack([ts[c] for c in ("x", "y", "z", "phi", "theta", "psi")])
    vels = np.column_stack([ts[f"{c}_true"] for c in ("u", "v", "w", "p", "q", "r")])
    ctrl = make_controller("asmc", v)
    ref = make_reference("circle")
    th = v.thrusters
    alloc = Allocator(effectiveness_matrix(th.positions, th.axes), th.f_min, th.f_max, v.allocation_weights,
                      v.priority_groups)
    out = []
    for k in range(len(states)):
        r = ref.sample(k * 0.005)

        def step():
            o = ctrl.update(k * 0.005, 0.005, states[k], vels[k], r)
            alloc.allocate(o.tau_v)

        out.append(timed(step))
    return out


def bench_plant(n: int):
    v = load_vehicle()
    hw = load_backend("inprocess")(v, seed=0)
    rng = np.random.default_rng(0)
    taus = rng.normal(0, 20, (n, 6))
    out = []
    for k in range(n):
        out.append(timed(lambda: hw.plant.step(0.005, taus[k])))
        if k % 200 == 0:
            hw.plant.x[6:] = 0.0  # keep the state in the operating range
    return out


def bench_rtf(repeats: int, estimator: str = "truth"):
    rtfs = []
    for _ in range(repeats):
        res = run_simulation(SimOptions(scenario="circle", duration=60.0, seed=0, estimator=estimator))
        rtfs.append(res.summary["real_time_factor"])
    return rtfs


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="fewer samples (a smoke run)")
    ap.add_argument("--estimator", default="truth", help="estimator in the loop for the real-time factor run")
    a = ap.parse_args()
    n = 2000 if a.quick else 12000
    report("asmc+allocation step", bench_controller(n))
    report("plant RK4 step", bench_plant(n))
    rtfs = bench_rtf(1 if a.quick else 3, a.estimator)
    med = statistics.median(rtfs)
    print(f"in-process 60 s circle (estimator {a.estimator}): real-time factor median {med:.1f}× "
          f"(runs: {', '.join(f'{r:.1f}' for r in rtfs)})   target ≥ {TARGET_RTF:.0f}× → ratio {med / TARGET_RTF:.2f}")


if __name__ == "__main__":
    main()
