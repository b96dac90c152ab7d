"""The loop test over Zenoh, measured: lockstep equality and speed, real-time loop timing, latency, budget.

Every run is ``rov-hil sil`` (two processes, ``tcp/127.0.0.1``, multicast scouting off) through
:func:`rov_hil_app.jobs.sil.run_sil`:

1. **Lockstep** circle against the in-process ``rov-hil sim`` with the same seed: max |Δ| of the
   true-state columns, the loop's real-time factor and the lockstep round trip (the simulator
   publishes the sensors of tick k → the command for k is back at the simulator).
2. **Real time at 200 Hz**: deadline misses, lateness p50/p99, and the end-to-end latency from a
   sensor sample's publication to the thruster command based on it. Per command:
   ``t_publish(command) − t_publish(newest sample received)``, both on one ``CLOCK_MONOTONIC``
   epoch; a command that had to use an older sample counts with that sample's age (target p99 ≤ 2 ms).
   The control node's ticks are triggered by the IMU sample due at each deadline (the default of
   ``rov-hil sil --realtime``); the trigger's wait (deadline → sample in the mailbox) is reported too.
3. **Compute budget** at 200 Hz and at 1 kHz: ``compute`` (tick start → command written) and
   ``tick busy`` (the whole tick, telemetry and flight recording included) as a fraction of the period;
   at 1 kHz also with the truth estimator (controller and allocation without the filter).
4. ``--sweep``: at 200 Hz, 10 s each, the fixed-phase loop (``--trigger none``) at several phases
   against the triggered one, and either without one CPU per process (``--no-pin``).

Usage::

    python bench/bench_sil.py [--duration 60] [--estimator ekf] [--sweep] [--out DIR]

The 60 s real-time run is the loop test's timing acceptance run (misses ≤ 0.1 %, p99 lateness ≤ 0.5 ms).
Each run is bounded by the launcher and its children are reaped by pid.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

# one BLAS thread in this process too, as in the children of `rov-hil sil` (rov_hil_app.jobs.sil.CHILD_ENV)
for _k, _v in {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}.items():
    os.environ.setdefault(_k, _v)

import numpy as np  # noqa: E402 - after the BLAS thread setting

from rov_hil_app.jobs.sil import SilOptions, run_sil  # noqa: E402
from rov_hil_app.jobs.simulate import SimOptions, run_simulation  # noqa: E402
from rov_hil.runtime.timeseries import POSE, VEL, read_csv  # noqa: E402

TRUE_STATE = POSE + [f"{c}_true" for c in VEL] + [f"u{i}" for i in range(1, 9)]


def ms(v) -> float:
    return float("nan") if v is None else 1000.0 * v


def lockstep(out: Path, duration: float, estimator: str, seed: int) -> dict:
    s = run_sil(SilOptions(scenario="circle", duration=duration, seed=seed, estimator=estimator), out)
    ref = run_simulation(SimOptions(scenario="circle", duration=duration, seed=seed, estimator=estimator))
    a, b = ref.timeseries.frame(), read_csv(out / "timeseries.csv")
    delta = max(float(np.max(np.abs(a[c] - b[c]))) for c in TRUE_STATE)
    rtt = s["latency"]["lockstep_round_trip"]
    return {"duration_s": duration, "estimator": estimator, "max_abs_delta_true_state": delta,
            "rows": int(len(b["t"])), "real_time_factor_loop": s["real_time_factor"],
            "real_time_factor_in_process": ref.summary["real_time_factor"],
            "wall_time_total_s": s["wall_time_total_s"],
            "round_trip_p50_ms": ms(rtt["p50_s"]), "round_trip_p99_ms": ms(rtt["p99_s"]),
            "compute_p50_ms": ms(s["loop"]["compute_p50_s"]), "compute_p99_ms": ms(s["loop"]["compute_p99_s"])}


def realtime(out: Path, duration: float, rate: float, estimator: str, seed: int, **kw) -> dict:
    s = run_sil(SilOptions(scenario="circle", duration=duration, seed=seed, estimator=estimator, rate_hz=rate,
                           realtime=True, **kw), out)
    loop, e2e, busy = s["loop"], s["latency"]["sensor_to_command"], s["tick_busy"]
    period = 1.0 / rate
    trig = s.get("trigger") or {}
    return {"rate_hz": rate, "duration_s": duration, "estimator": estimator, "phase_ms": 1000 * s["phase_s"],
            "options": {k: v for k, v in kw.items()}, "ticks": loop["ticks"], "deadlines": loop["deadlines"],
            "trigger": trig.get("channel"), "trigger_timeouts": trig.get("timeouts"),
            "trigger_wait_p50_ms": ms(loop["wait_p50_s"]), "trigger_wait_p99_ms": ms(loop["wait_p99_s"]),
            "deadline_misses": loop["overruns"], "deadline_miss_pct": loop["deadline_miss_pct"],
            "lateness_p50_ms": ms(loop["lateness_p50_s"]), "lateness_p99_ms": ms(loop["lateness_p99_s"]),
            "lateness_max_ms": ms(loop["lateness_max_s"]),
            "sensor_to_command_p50_ms": ms(e2e["p50_s"]), "sensor_to_command_p99_ms": ms(e2e["p99_s"]),
            "compute_p50_of_period": loop["compute_p50_s"] / period,
            "compute_p99_of_period": loop["compute_p99_s"] / period,
            "busy_p50_of_period": busy["p50_s"] / period, "busy_p99_of_period": busy["p99_s"] / period,
            "simulator_misses": s["simulator_loop"]["overruns"],
            "acceptance": {k: c["pass"] for k, c in s["acceptance"].items()}}


def report(results: dict, estimator: str) -> None:
    """Print the results as a few lines."""
    ls = results["lockstep"]
    print(f"rov-hil sil, 2 processes over Zenoh on 127.0.0.1, estimator {estimator}")
    print(f"  lockstep circle {ls['duration_s']:.0f} s: max |Δ| true state vs rov-hil sim "
          f"{ls['max_abs_delta_true_state']:.3g} ({ls['rows']} rows); loop {ls['real_time_factor_loop']:.2f}× real "
          f"time (in-process {ls['real_time_factor_in_process']:.2f}×), {ls['wall_time_total_s']:.1f} s wall with "
          f"start-up")
    print(f"    round trip sensors → command back p50 {ls['round_trip_p50_ms']:.3f} ms, "
          f"p99 {ls['round_trip_p99_ms']:.3f} ms")
    for key in ("realtime_200hz", "realtime_1khz", "realtime_1khz_truth"):
        r = results.get(key)
        if r is None:
            continue
        print(f"  real time {r['rate_hz']:.0f} Hz, {r['duration_s']:.0f} s, {r['estimator']}: misses "
              f"{r['deadline_misses']}/{r['deadlines']} ({r['deadline_miss_pct']:.3f} %), lateness p50 "
              f"{r['lateness_p50_ms']:.3f} / p99 {r['lateness_p99_ms']:.3f} ms; sensor → command p50 "
              f"{r['sensor_to_command_p50_ms']:.3f} / p99 {r['sensor_to_command_p99_ms']:.3f} ms")
        if key == "realtime_200hz":
            p99 = r["sensor_to_command_p99_ms"]
            print(f"    sensor → command p99 / target 2 ms = {p99 / 2.0:.2f} ({'met' if p99 <= 2.0 else 'MISSED'})")
        if r["trigger"]:
            print(f"    ticks triggered by {r['trigger']}: wait for the sample p50 {r['trigger_wait_p50_ms']:.3f} / "
                  f"p99 {r['trigger_wait_p99_ms']:.3f} ms, {r['trigger_timeouts']} of {r['ticks']} ran at the bound")
        print(f"    budget: compute p50 {100 * r['compute_p50_of_period']:.1f} % / p99 "
              f"{100 * r['compute_p99_of_period']:.1f} % of the period; whole tick p50 "
              f"{100 * r['busy_p50_of_period']:.1f} % / p99 {100 * r['busy_p99_of_period']:.1f} %; "
              f"simulator misses {r['simulator_misses']}")
    for r in results.get("sweep_200hz", []):
        print(f"  sweep {r['options']} (phase {r['phase_ms']:.1f} ms, trigger {r['trigger'] or 'none'}): misses "
              f"{r['deadline_misses']}, lateness p99 "
              f"{r['lateness_p99_ms']:.3f} ms, sensor → command p50 {r['sensor_to_command_p50_ms']:.3f} / p99 "
              f"{r['sensor_to_command_p99_ms']:.3f} ms")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0, help="[s] the 200 Hz real-time run")
    ap.add_argument("--lockstep-duration", type=float, default=60.0, help="[s] the lockstep circle")
    ap.add_argument("--khz-duration", type=float, default=10.0, help="[s] the 1 kHz real-time run")
    ap.add_argument("--estimator", default="ekf", choices=("ekf", "ukf", "truth"))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--sweep", action="store_true",
                    help="also compare fixed phases, the trigger and CPU pinning at 200 Hz (10 s each)")
    ap.add_argument("--out", default=None, help="keep the runs here (default: a temporary folder)")
    a = ap.parse_args(argv)
    root = Path(a.out) if a.out else Path(tempfile.mkdtemp(prefix="bench-sil-"))
    results = {"lockstep": lockstep(root / "lockstep", a.lockstep_duration, a.estimator, a.seed),
               "realtime_200hz": realtime(root / "rt200", a.duration, 200.0, a.estimator, a.seed),
               "realtime_1khz": realtime(root / "rt1000", a.khz_duration, 1000.0, a.estimator, a.seed)}
    if a.estimator != "truth":  # the same at 1 kHz without the filter: controller + allocation only
        results["realtime_1khz_truth"] = realtime(root / "rt1000t", a.khz_duration, 1000.0, "truth", a.seed)
    if a.sweep:
        results["sweep_200hz"] = [
            realtime(root / f"sweep{i}", 10.0, 200.0, a.estimator, a.seed, **kw)
            for i, kw in enumerate(({"trigger": "none", "phase": 0.001}, {"trigger": "none", "phase": 0.0015},
                                    {"trigger": "none", "phase": 0.002}, {"trigger": "auto"},
                                    {"trigger": "none", "phase": 0.0015, "pin": False},
                                    {"trigger": "auto", "pin": False}))]
    report(results, a.estimator)
    print(f"  runs kept in {root}")
    print(json.dumps(results, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
