"""Benchmark the estimators (EKF vs UKF): step time percentiles and accuracy on the paper's circle.

The truth is the open-loop kinematic circle of :func:`rov_hil.estimation.validation.circle_with_wobble`
(R = 3 m, V = 0.5 m/s, ψ = π/2 + ωt, with small roll, pitch and heave oscillations); the simulated
sensors (``firmware_sim.sensors``) sample it, and each estimator is stepped at the control rate of
the vehicle config. Sensor simulation is outside the timed region: only ``est.step`` (prediction and
every update that arrived in the tick, plus the output prediction) is timed.

Usage::

    python bench/bench_estimator.py [--kinds ekf ukf] [--seeds 3] [--duration 20] [--vehicle bluerov2_heavy]
                                    [--repeat 1] [--breakdown]

Prints the machine load (1-minute load average before and after) and a pure-Python reference time,
so numbers from a shared machine can be judged; then one line per estimator and repetition:
p50 / p99 / max wall-clock step time [µs], p50 / p99 thread CPU time [µs] (the wall-clock tail
includes time the process was descheduled), RMS position [mm], yaw and roll/pitch [deg], linear
velocity [cm/s] over t ≥ 2 s, accuracy per microsecond = 1 / (RMS position [mm] · p50 [µs]), and
how much faster than real time the estimator alone runs. With ``--repeat N`` (N > 1) a last line
per estimator gives the median of each timing column over the repetitions. ``--breakdown`` adds,
for the first estimator, the step time by kind of tick: IMU samples only, with a depth update, with
an arm update, with an arm update that recomputes R_arm.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import time
import timeit

import numpy as np

from firmware_sim.sensors import SensorSuite
from rov_hil.config import load_vehicle
from rov_hil.contract.messages import ArmJoints, DepthSample, ImuSample
from rov_hil.estimation import make_estimator
from rov_hil.estimation.validation import body_motion, circle_with_wobble, state_error

TICK_KINDS = ("imu only", "+ depth", "+ arm", "+ arm, R_arm recomputed", "+ arm + depth")


def _fused(est, name: str) -> int:
    counters = est.counters.get(name)
    return 0 if counters is None else counters["accepted"] + counters["rejected"]


def _tick_kind(arm: int, depth: int, refreshed: bool) -> str:
    if arm and depth:
        return TICK_KINDS[4]
    if arm:
        return TICK_KINDS[3] if refreshed else TICK_KINDS[2]
    return TICK_KINDS[1] if depth else TICK_KINDS[0]


def run_once(cfg, kind: str, seed: int, duration: float, kinds_out: list | None = None
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Wall and thread-CPU step times [s], errors [η error (6), ν error (6)] for t ≥ 2 s of one run.

    With ``kinds_out`` (a list), the kind of every tick (:data:`TICK_KINDS`) is appended to it.
    """
    dt = 1.0 / cfg.control_rate_hz
    suite = SensorSuite(cfg, seed=seed)
    est = make_estimator(cfg, kind)
    eta0, eta_d0, eta_dd0 = circle_with_wobble(0.0)
    nu0, _ = body_motion(eta0, eta_d0, eta_dd0)
    est.reset(eta0, nu0, 0.0)
    arm_model = getattr(est, "arm_model", None)
    times, cpu, errs = [], [], []
    for k in range(int(round(duration / dt)) + 1):
        t = k * dt
        eta, eta_d, eta_dd = circle_with_wobble(t)
        nu, nu_dot = body_motion(eta, eta_d, eta_dd)
        ms = suite.sample(t, eta, nu, nu_dot)
        arm = [m for m in ms if isinstance(m, ArmJoints)]
        imu = [m for m in ms if isinstance(m, ImuSample)]
        depth = [m for m in ms if isinstance(m, DepthSample)]
        if kinds_out is not None:
            before = (_fused(est, "arm"), _fused(est, "depth"), arm_model.refreshes if arm_model else 0)
        c0, t0 = time.thread_time_ns(), time.perf_counter_ns()
        st = est.step(t, arm, imu, depth)
        times.append((time.perf_counter_ns() - t0) * 1e-9)
        cpu.append((time.thread_time_ns() - c0) * 1e-9)
        if kinds_out is not None:
            kinds_out.append(_tick_kind(_fused(est, "arm") - before[0], _fused(est, "depth") - before[1],
                                        (arm_model.refreshes if arm_model else 0) > before[2]))
        if t >= 2.0:
            errs.append(np.concatenate([state_error(eta, st.eta), nu - st.nu]))
    return np.array(times), np.array(cpu), np.array(errs)


def summarize(times: np.ndarray, cpu: np.ndarray, errs: np.ndarray) -> dict[str, float]:
    us, cpu_us = times * 1e6, cpu * 1e6
    pos = math.sqrt(float(np.mean(np.sum(errs[:, :3] ** 2, axis=1))))
    return {
        "p50_us": float(np.percentile(us, 50)),
        "p99_us": float(np.percentile(us, 99)),
        "max_us": float(np.max(us)),
        "cpu_p50_us": float(np.percentile(cpu_us, 50)),
        "cpu_p99_us": float(np.percentile(cpu_us, 99)),
        "rms_pos_mm": 1e3 * pos,
        "rms_yaw_deg": math.degrees(math.sqrt(float(np.mean(errs[:, 5] ** 2)))),
        "rms_att_deg": math.degrees(math.sqrt(float(np.mean(np.sum(errs[:, 3:5] ** 2, axis=1))))),
        "rms_vel_cm_s": 1e2 * math.sqrt(float(np.mean(np.sum(errs[:, 6:9] ** 2, axis=1)))),
    }


def print_breakdown(times: np.ndarray, kinds: list[str]) -> None:
    us = times * 1e6
    labels = np.array(kinds)
    print(f"{'tick':>26} {'share':>7} {'p50_us':>8} {'p99_us':>8}")
    for name in TICK_KINDS:
        sel = us[labels == name]
        if len(sel):
            print(f"{name:>26} {100 * len(sel) / len(us):6.1f}% {np.percentile(sel, 50):8.1f} "
                  f"{np.percentile(sel, 99):8.1f}")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--kinds", nargs="+", default=["ekf", "ukf"])
    p.add_argument("--seeds", type=int, default=3, help="seeds 0..N-1")
    p.add_argument("--duration", type=float, default=20.0, help="[s] simulated time per run")
    p.add_argument("--vehicle", default="bluerov2_heavy")
    p.add_argument("--repeat", type=int, default=1, help="repetitions of the whole measurement")
    p.add_argument("--breakdown", action="store_true", help="step time by kind of tick (first kind)")
    a = p.parse_args(argv)
    cfg = load_vehicle(a.vehicle)
    ref_us = min(timeit.repeat("sum(range(1000))", number=2000, repeat=5)) / 2000 * 1e6
    load0 = os.getloadavg()[0]
    print(f"vehicle {cfg.name}, control {cfg.control_rate_hz:.0f} Hz, {a.seeds} seeds x {a.duration:.0f} s circle; "
          f"{os.cpu_count()} CPUs, load average {load0:.2f}, reference sum(range(1000)) {ref_us:.1f} us")
    header = ("kind", "p50_us", "p99_us", "max_us", "cpu_p50_us", "cpu_p99_us", "rms_pos_mm", "rms_yaw_deg",
              "rms_att_deg", "rms_vel_cm_s", "acc_per_us", "x_realtime")
    print(" ".join(f"{h:>12}" for h in header))
    breakdown = None
    for kind in a.kinds:
        rows = []
        for _ in range(max(1, a.repeat)):
            times, cpu, errs = [], [], []
            kinds_out = [] if a.breakdown and breakdown is None else None
            for seed in range(a.seeds):
                ti, cp, er = run_once(cfg, kind, seed, a.duration, kinds_out)
                times.append(ti)
                cpu.append(cp)
                errs.append(er)
            s = summarize(np.concatenate(times), np.concatenate(cpu), np.concatenate(errs))
            s["acc_per_us"] = 1.0 / (s["rms_pos_mm"] * s["p50_us"])
            s["x_realtime"] = (a.duration * a.seeds) / float(np.sum(np.concatenate(times)))
            rows.append(s)
            if kinds_out is not None:
                breakdown = (kind, np.concatenate(times), kinds_out)
            row = [kind] + [f"{s[k]:.4g}" for k in header[1:11]] + [f"{s['x_realtime']:.1f}"]
            print(" ".join(f"{c:>12}" for c in row))
        if len(rows) > 1:
            med = {k: statistics.median(r[k] for r in rows) for k in header[1:]}
            row = [f"{kind} median"] + [f"{med[k]:.4g}" for k in header[1:11]] + [f"{med['x_realtime']:.1f}"]
            print(" ".join(f"{c:>12}" for c in row))
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    if breakdown is not None:
        print(f"\n{breakdown[0]}: step time by kind of tick (repetition 1)")
        print_breakdown(breakdown[1], breakdown[2])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
