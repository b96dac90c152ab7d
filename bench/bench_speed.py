"""The compiled hot paths against the readable versions, side by side in one run.

Run:  python bench/bench_speed.py [--repeat 3] [--baseline DIR] [--quick]

1. **Kernels**: each compiled kernel of :mod:`rov_hil.jit` against its readable twin on the same
   inputs (states from a real circle run), in alternating blocks: p50 / p99 of the thread's CPU
   time per call and the ratio of the medians (readable / compiled); then the estimator's whole
   step, readable and compiled, replayed on the samples every tick of a circle run gave it.
2. **Real-time factor** of the in-process 60 s circle with the EKF (``rov-hil sim``'s loop),
   alternating runs with the compiled kernels off (the readable code) and on, from the loop's wall
   time and per CPU second of the run (what a core of its own would give; on a shared host the
   wall figure includes waiting for the CPU); with ``--baseline DIR``
   (a source tree of an earlier commit, e.g. ``git archive <commit> | tar -x -C DIR``) also
   ``rov-hil sim`` of that tree as a child process, alternated with this tree's, both without the
   flight log, and this tree's with it (the default of ``rov-hil sim``: what the log costs).
3. **Sweep cost**: the wall time of whole 60 s ASMC circles (assembly, loop, summary) on a few
   seeds, and what 1 000 of them take on two worker processes at that rate.

Medians and ratios are what to compare on a shared machine (the tails include other work).
"""

from __future__ import annotations

import argparse
import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from rov_hil import jit
from rov_hil_app.jobs.simulate import SimOptions, run_simulation

TARGET_RTF = 50.0
TARGET_SWEEP_S = 600.0  # 1 000 runs on two cores
TICKS = 12001  # the 60 s circle at the vehicle's 200 Hz, both ends included


def pct(x, q):
    return float(np.percentile(np.asarray(x), q))


def cpu_us(fn, n: int) -> list[float]:
    out = []
    for _ in range(n):
        c0 = time.thread_time_ns()
        fn()
        out.append((time.thread_time_ns() - c0) / 1000.0)
    return out


def side_by_side(name: str, slow, fast, n: int, blocks: int = 6) -> None:
    """Alternate blocks of n calls of each; print p50/p99 and the ratio of the medians."""
    s, f = [], []
    for _ in range(blocks):
        s += cpu_us(slow, n)
        f += cpu_us(fast, n)
    ms, mf = pct(s, 50), pct(f, 50)
    print(f"{name:28s} readable p50 {ms:7.1f} µs p99 {pct(s, 99):7.1f} µs | compiled p50 {mf:6.1f} µs "
          f"p99 {pct(f, 99):6.1f} µs | ratio {ms / mf:5.1f}×")


def with_kernels(enabled: bool, build):
    old = jit.set_enabled(enabled)
    try:
        return build()
    finally:
        jit.set_enabled(old)


def bench_kernels(quick: bool) -> None:
    from firmware_sim.plant import TruthPlant
    from firmware_sim.truth import SimConditions, make_disturbance, truth_params
    from rov_hil.allocation.effectiveness import effectiveness_matrix
    from rov_hil.allocation.isolation import IsolationSettings, ThrusterIsolation
    from rov_hil.arm import ArmGeometry
    from rov_hil.config import load_vehicle
    from rov_hil.estimation.backends import EkfCore
    from rov_hil.estimation.measurements import ArmPoseModel
    from rov_hil.estimation.process import ProcessNoise
    from rov_hil.estimation.specs import SensorSpecs
    from rov_hil.model import VehicleModel

    n = 200 if quick else 1000
    v = load_vehicle()
    run = run_simulation(SimOptions(scenario="circle", duration=2.0, seed=0))
    ts = run.timeseries.frame()
    k = len(ts["t"]) // 2
    eta = np.array([ts[c][k] for c in ("x", "y", "z", "phi", "theta", "psi")])
    nu = np.array([ts[f"{c}_true"][k] for c in ("u", "v", "w", "p", "q", "r")])
    u = np.array([ts[f"u_cmd{i}"][k] for i in range(1, 9)])
    rng = np.random.default_rng(0)
    cond = SimConditions.load("paper")
    tp, dist = truth_params(v.params, cond, rng), make_disturbance(cond, rng)
    tau = rng.normal(0, 10, 6)

    plants = [with_kernels(e, lambda: TruthPlant(tp, dist, eta0=eta, nu0=nu)) for e in (False, True)]
    side_by_side("plant RK4 step", lambda: plants[0].step(0.0025, tau), lambda: plants[1].step(0.0025, tau), n)

    from firmware_sim.inprocess import create

    vehicles = [with_kernels(e, lambda: create(v, seed=0, eta0=eta)) for e in (False, True)]  # truth only
    side_by_side("vehicle tick (2 substeps)", lambda: vehicles[0].advance(0.0, 0.005, u),
                 lambda: vehicles[1].advance(0.0, 0.005, u), n)

    geoms = [with_kernels(e, lambda: ArmGeometry.from_config(v)) for e in (False, True)]
    q = geoms[0].inverse(eta)
    q0 = q + 1e-4  # a warm start as the simulator's extrapolation gives it
    side_by_side("arm IK solve (warm)", lambda: geoms[0].solve_counted(eta, q0), lambda: geoms[1].solve_counted(eta, q0), n)

    noise = ProcessNoise(1.7e-4, 6e-4, 1e-5, 1e-4)
    cores = [with_kernels(e, lambda: EkfCore(noise, 9.81)) for e in (False, True)]
    x = np.r_[eta, nu[:3], np.zeros(6)]
    P = np.diag(np.full(15, 1e-4))
    gyro, accel = nu[3:], np.array([0.0, 0.0, -9.81])

    def predict(c):
        c.set_state(x, P)
        c.predict(gyro, accel, 0.005)

    side_by_side("EKF predict", lambda: predict(cores[0]), lambda: predict(cores[1]), n)
    meas = ArmPoseModel(geoms[0], SensorSpecs.from_config(v).arm).measurement(q + 1e-5, 0.0)

    def update(c):
        c.set_state(x, P)
        c.update_pose(meas, 1e9)

    side_by_side("EKF pose update", lambda: update(cores[0]), lambda: update(cores[1]), n)

    from rov_hil.estimation import make_estimator

    ests = [with_kernels(e, lambda: make_estimator(v, "ekf")) for e in (False, True)]
    for est in ests:  # the output 15 ms past the horizon, over the IMU samples of the last 40 ms
        est.reset(eta, nu, 1.0)
        est.core.set_state(x, P)
        for i in range(8):
            est._imu.add(0.985 + 0.005 * i, (*gyro.tolist(), *accel.tolist()))
    side_by_side("estimator output", lambda: ests[0]._output(1.015), lambda: ests[1]._output(1.015), n)
    bench_estimator_step(quick)

    from rov_hil.control.factory import make_controller
    from rov_hil.control.reference import make_reference

    ctrls = [with_kernels(e, lambda: make_controller("asmc", v)) for e in (False, True)]
    ref = make_reference("circle").sample(ts["t"][k])
    eta_hat = np.array([ts[f"{c}_hat"][k] for c in ("x", "y", "z", "phi", "theta", "psi")])
    nu_hat = np.array([ts[f"{c}_hat"][k] for c in ("u", "v", "w", "p", "q", "r")])
    side_by_side("ASMC step", lambda: ctrls[0].update(0.0, 0.005, eta_hat, nu_hat, ref),
                 lambda: ctrls[1].update(0.0, 0.005, eta_hat, nu_hat, ref), n)

    th = v.thrusters
    B = effectiveness_matrix(th.positions, th.axes)
    isos = [with_kernels(e, lambda: ThrusterIsolation(IsolationSettings(solve_s=1e9), VehicleModel(v.params), B,
                                                      th.time_constant)) for e in (False, True)]
    healthy = np.ones(th.count, dtype=bool)
    side_by_side("residual check tick", lambda: isos[0].update(0.005, eta, nu, u, healthy),
                 lambda: isos[1].update(0.005, eta, nu, u, healthy), n)


def bench_estimator_step(quick: bool) -> None:
    """KalmanEstimator.step alone, readable and compiled, on the inputs it had in a circle run
    (every tick's samples recorded, then replayed to fresh estimators; thread CPU time per step)."""
    from rov_hil.config import load_vehicle
    from rov_hil.estimation import make_estimator
    from rov_hil.estimation.filter import KalmanEstimator

    calls = []
    step = KalmanEstimator.step

    def recording(self, t, arm=(), imu=(), depth=(), truth=None):
        calls.append((t, list(arm), list(imu), list(depth)))
        return step(self, t, arm, imu, depth, truth)

    KalmanEstimator.step = recording  # type: ignore[method-assign]
    try:
        run_simulation(SimOptions(scenario="circle", duration=10.0 if quick else 60.0, seed=0))
    finally:
        KalmanEstimator.step = step  # type: ignore[method-assign]
    v = load_vehicle()
    times: dict[bool, list[float]] = {False: [], True: []}
    for _ in range(2 if quick else 3):
        for enabled in (False, True):
            est = with_kernels(enabled, lambda: make_estimator(v, "ekf"))
            for t, arm, imu, depth in calls:
                c0 = time.thread_time_ns()
                est.step(t, arm, imu, depth)
                times[enabled].append((time.thread_time_ns() - c0) / 1000.0)
    s, f = times[False], times[True]
    print(f"{'estimator step (circle)':28s} readable mean {statistics.fmean(s):6.1f} µs p50 {pct(s, 50):6.1f} µs | "
          f"compiled mean {statistics.fmean(f):5.1f} µs p50 {pct(f, 50):5.1f} µs | ratio of means "
          f"{statistics.fmean(s) / statistics.fmean(f):4.1f}×  ({len(calls)} steps)")


def rtf_in_process(enabled: bool) -> tuple[float, float]:
    """(real-time factor of the loop's wall time, of the run's CPU time: what a free core would give)."""
    c0 = time.process_time()
    res = with_kernels(enabled, lambda: run_simulation(SimOptions(scenario="circle", duration=60.0, seed=0)))
    return res.summary["real_time_factor"], 60.0 / (time.process_time() - c0)


_RTF = re.compile(r"real-time factor ([0-9.]+)×")


def rtf_cli(tree: str, flight_log: bool = False) -> tuple[float, float]:
    """``rov-hil sim --scenario circle`` of the source tree ``tree`` in a child process: the real-time
    factor it prints, and 60 s over the child's whole CPU time (imports and CSV included).

    Without ``flight_log`` a tree whose sim writes ``flight.mcap`` by default is given
    ``--no-flight-log``, so trees from before and after that default compare like for like.
    """
    env = dict(os.environ, PYTHONPATH=tree)
    log_flag = [] if flight_log or "--no-flight-log" not in (Path(tree) / "rov_hil_app" / "cli.py").read_text() \
        else ["--no-flight-log"]
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    with tempfile.TemporaryDirectory() as out:
        p = subprocess.run([sys.executable, "-m", "rov_hil_app", "sim", "--scenario", "circle", "--no-plots",
                            *log_flag, "--out", out], env=env, capture_output=True, text=True, timeout=900, cwd=tree)
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    m = _RTF.search(p.stdout)
    if m is None:
        raise RuntimeError(f"no real-time factor in the output of {tree}: {p.stdout[-500:]} {p.stderr[-500:]}")
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    return float(m.group(1)), 60.0 / cpu


def bench_rtf(repeat: int, baseline: str | None) -> None:
    runs: dict[str, list[tuple[float, float]]] = {"readable (kernels off)": [], "compiled": []}
    here = str(Path(__file__).resolve().parents[1])
    if baseline:
        runs["baseline tree (child)"], runs["this tree (child)"], runs["this tree, log (child)"] = [], [], []
    rtf_in_process(True)  # compile or load the kernels once before timing
    for _ in range(repeat):
        runs["readable (kernels off)"].append(rtf_in_process(False))
        runs["compiled"].append(rtf_in_process(True))
        if baseline:
            runs["baseline tree (child)"].append(rtf_cli(baseline))
            runs["this tree (child)"].append(rtf_cli(here))
            runs["this tree, log (child)"].append(rtf_cli(here, flight_log=True))
    med = {k: statistics.median(r for r, _ in v) for k, v in runs.items()}
    cpu = {k: statistics.median(c for _, c in v) for k, v in runs.items()}
    for k, v in runs.items():
        print(f"60 s circle, EKF, {k:24s} real-time factor median {med[k]:5.1f}× "
              f"(runs {', '.join(f'{r:.1f}' for r, _ in v)}); per CPU second {cpu[k]:5.1f}× "
              f"(runs {', '.join(f'{c:.1f}' for _, c in v)})   target ≥ {TARGET_RTF:.0f}× → ratio {med[k] / TARGET_RTF:.2f}")
    for a, b in (("compiled", "readable (kernels off)"), ("this tree (child)", "baseline tree (child)"),
                 ("this tree, log (child)", "this tree (child)")):
        if a in med:
            # the runs alternate: each pair shared the host's load, so its ratio is steadier than the medians'
            pairs = [x / y for (x, _), (y, _) in zip(runs[a], runs[b])]
            print(f"{a} / {b}: wall {med[a] / med[b]:.2f}×, CPU {cpu[a] / cpu[b]:.2f}×; wall per pair median "
                  f"{statistics.median(pairs):.2f}× (pairs {', '.join(f'{r:.2f}' for r in pairs)}); "
                  f"per tick {1e6 * 60.0 / med[b] / TICKS:.0f} → {1e6 * 60.0 / med[a] / TICKS:.0f} µs (loop wall, medians)")


def bench_sweep(seeds: int) -> None:
    walls = []
    for seed in range(seeds):
        t0 = time.perf_counter()
        run_simulation(SimOptions(scenario="circle", controller="asmc", duration=60.0, seed=seed))
        walls.append(time.perf_counter() - t0)
    med = statistics.median(walls)
    total = 1000 * med / 2
    print(f"whole 60 s ASMC circle (assembly, loop, summary): median {med:.2f} s over {seeds} seeds → 1 000 runs on "
          f"two workers ≈ {total / 60:.1f} min   target ≤ {TARGET_SWEEP_S / 60:.0f} min → ratio {total / TARGET_SWEEP_S:.2f}")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3, help="real-time factor runs of each kind")
    ap.add_argument("--baseline", default=None, help="source tree of an earlier commit to run beside this one")
    ap.add_argument("--seeds", type=int, default=4, help="seeds of the sweep-cost runs")
    ap.add_argument("--quick", action="store_true", help="fewer samples (a smoke run)")
    a = ap.parse_args()
    bench_kernels(a.quick)
    bench_rtf(1 if a.quick else a.repeat, a.baseline)
    bench_sweep(1 if a.quick else a.seeds)


if __name__ == "__main__":
    main()
