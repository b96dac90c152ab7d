"""``rov-hil sim``: the paper's scenarios, everything in one process, lockstep.

Assembles vehicle config → nominal model → controller → reference → estimator → control core, and
the simulated vehicle from the hardware-backend registry; runs lockstep; writes ``timeseries.csv``,
``summary.json``, the control node's flight log ``flight.mcap`` (unless ``--no-flight-log``) and
the figures.
"""

from __future__ import annotations

import json
import logging
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from firmware_sim.variation import Variation, draw
from rov_hil.config import load_vehicle
from rov_hil_app.report.metrics import summarize
from rov_hil_app.options import vary_spec
from rov_hil_app.report.text import acceptance_lines, json_default
from rov_hil_app.hardware import load_backend
from rov_hil_app.jobs.scenario_options import ScenarioOptions
from rov_hil_app.progress import Progress
from rov_hil.runtime.assembly import CoreSpec, build_core
from rov_hil.runtime.core import ControlCore
from rov_hil.runtime.node import run_in_process
from rov_hil.runtime.timeseries import TimeseriesRecorder

log = logging.getLogger(__name__)


@dataclass
class SimOptions(ScenarioOptions):
    """Options of one simulated run (the CLI flags of ``rov-hil sim``)."""

    vary: Variation = Variation()  # spreads beyond the conditions file (a sweep's; none by default)


@dataclass
class SimResult:
    options: SimOptions
    timeseries: TimeseriesRecorder
    summary: dict
    core: ControlCore
    hardware: object
    wall_time_s: float
    flight_log: Path | None = None  # the flight log the run wrote, if any


def core_spec(opts: SimOptions) -> CoreSpec:
    """The core of an in-process run (no operator: it follows the scenario, armed from the start)."""
    return CoreSpec(controller=opts.controller, adaptation_sign=opts.adaptation_sign, scenario=opts.scenario,
                    reference=opts.reference, estimator=opts.estimator)


def run_simulation(opts: SimOptions, sensors=None, flight_log: str | Path | None = None,
                   progress: Progress | None = None, progress_offset_s: float = 0.0) -> SimResult:
    """Run one scenario in-process and return its time series and summary.

    With ``flight_log`` the control node's flight recorder writes every tick there (MCAP), as on
    the vehicle. Lockstep time does not depend on the wall clock, so the recorder is lossless: when
    its writer falls behind, the loop waits for room in the queue (back-pressure) instead of
    dropping ticks, and the queue stays bounded however long the run.
    A ``progress`` reporter (when enabled) is told the simulated time, this run starting at
    ``progress_offset_s`` of its job; a disabled one adds no hook to the loop at all.
    """
    from firmware_sim.faults import check_faults_for  # noqa: PLC0415

    faults = check_faults_for(opts.faults, None, loop_test=False, realtime=False)  # before any work: refused at once
    vehicle = load_vehicle(opts.vehicle)
    rate = opts.rate_hz or vehicle.control_rate_hz
    duration = opts.resolved_duration()
    perturbation = draw(opts.vary, opts.seed, vehicle.thrusters.count)
    start = np.zeros(6)  # the scenario's start pose (the paper's: the origin)
    eta0 = start + perturbation.start  # where the vehicle is: the estimator starts there, the reference at start
    core = build_core(core_spec(opts), vehicle, eta0, reference_start=start)
    if sensors is None and opts.estimator != "truth":
        sensors = "default"  # the simulator's own sensor models
    create = load_backend("inprocess")
    hw = create(vehicle, conditions=opts.conditions, seed=opts.seed, eta0=eta0, disturbance=opts.disturbance,
                sensors=sensors, faults=faults, perturbation=perturbation)
    n = int(round(duration * rate)) + 1
    rec = TimeseriesRecorder(n, vehicle.thrusters.count)
    rec.set_adaptive(getattr(core.controller, "adaptive", False))
    recorder = None
    if flight_log is not None:
        from rov_hil.runtime.recorder import FlightRecorder  # noqa: PLC0415

        Path(flight_log).parent.mkdir(parents=True, exist_ok=True)
        recorder = FlightRecorder(flight_log, lossless=True, metadata={
            "vehicle": vehicle.name, "rate_hz": rate, "controller": opts.controller, "scenario": opts.scenario,
            "estimator": opts.estimator, "clock": "lockstep (in-process)", "seed": opts.seed})
    t0 = time.perf_counter()
    hook = progress.tick_hook(rate, progress_offset_s) if progress is not None and progress.enabled else None
    report = run_in_process(core, hw, rate, duration, timeseries=rec, recorder=recorder, on_tick=hook)
    if progress is not None:
        progress.update(progress_offset_s + (rec.n - 1) / rate)
    wall = time.perf_counter() - t0
    loop = loop_summary(report)
    if recorder is not None and "flight_log" in loop:
        loop["flight_log"]["waited"] = recorder.waited  # ticks the loop waited for the writer (lossless)
    summary = run_summary(opts, vehicle.name, rate, duration, rec, core, wall, loop=loop,
                          perturbation=perturbation.summary())
    return SimResult(opts, rec, summary, core, hw, wall, None if flight_log is None else Path(flight_log))


def loop_summary(report) -> dict:
    """What the control node's loop reports of an in-process run (its ``NodeReport``)."""
    out = {"ticks": report.ticks, "stop_reason": report.stop_reason,
           "health_transitions": report.health_transitions, "neutral_while_armed": report.neutral_while_armed,
           "timeseries_rows_lost": report.timeseries_rows_lost}
    if report.recorder:
        out["flight_log"] = {k: report.recorder.get(k) for k in ("path", "written", "dropped", "unfit", "error")}
    return out


def run_summary(opts: SimOptions, vehicle_name: str, rate: float, duration: float, rec: TimeseriesRecorder,
                core: ControlCore, wall: float, **extra) -> dict:
    """The ``summary.json`` of a run: options, timing, metrics, core counters, acceptance checks.

    The real-time factor is the simulated time actually run (``rec.n − 1`` periods) over the wall
    time, so a run that stopped early reports what it did. ``extra`` keys are added as they are.
    """
    ts = rec.frame()
    simulated = (rec.n - 1) / rate
    summary = {
        **opts.header(vehicle_name),
        "vary": vary_spec(opts.vary),
        "rate_hz": rate,
        "duration_s": duration,
        "ticks": rec.n,
        "wall_time_s": wall,
        "real_time_factor": simulated / wall if wall > 0 else math.inf,
        "metrics": summarize(ts, 1.0 / rate, rho_max=getattr(core.controller.gains, "rho_max", None)),
        "counters": asdict(core.counters),
        "isolation": core.isolation.report() if core.isolation is not None else None,
        **extra,
    }
    summary["acceptance"] = acceptance(opts.scenario, ts, summary["metrics"])
    return summary


def acceptance(scenario: str, ts: dict, m: dict) -> dict:
    """The paper scenario's bounds, each with its measured value, and the estimate's health counts.

    The last-10-s RMS is evaluated only on a run of at least 20 s, whose last 10 s come after the
    10 s the scenarios allow to settle; like a window a run did not reach, it is None otherwise.
    """
    checks: dict = {}
    t = ts["t"]
    last_10s = m["rms_position_last_10s_m"] if t.size and t[-1] >= 20.0 - 1e-9 else math.nan
    if scenario == "point-to-point":
        checks["position_within_5cm_after_10s"] = {"measured_m": m["peak_position_error_after_10s_m"], "bound_m": 0.05}
        checks["yaw_within_1deg_after_10s"] = {"measured_deg": m["peak_yaw_error_after_10s_deg"], "bound_deg": 1.0}
        checks["rms_position_last_10s"] = {"measured_m": last_10s, "bound_m": 0.01}
    elif scenario == "circle":
        checks["position_within_5cm_after_10s"] = {"measured_m": m["peak_position_error_after_10s_m"], "bound_m": 0.05}
        checks["rms_position_after_15s"] = {"measured_m": m["rms_position_after_15s_m"], "bound_m": 0.02}
    elif scenario == "station-keeping":
        checks["rms_position_last_10s"] = {"measured_m": last_10s, "bound_m": 0.015}
    # a degraded estimate (coasting on its prediction) is flown on and counted; a bad one is not
    health = ts["health"]
    checks["estimate_never_bad"] = {"measured_bad_ticks": int(np.sum(health == 2)), "bound_bad_ticks": 0,
                                    "degraded_ticks": int(np.sum(health == 1))}
    for c in checks.values():
        k = next(k for k in c if k.startswith("measured"))
        b = next(k for k in c if k.startswith("bound"))
        # a window the run did not reach (e.g. t ≥ 15 s of a 12 s run) is not evaluated: None
        c["pass"] = None if math.isnan(c[k]) else bool(c[k] <= c[b])
    return checks


def acceptance_exit_code(checks: dict) -> int:
    """1 when an acceptance check failed (so scripts can rely on the exit code), else 0; a check the
    run was too short to evaluate (``pass`` None) fails nothing."""
    return 1 if any(c.get("pass") is False for c in checks.values()) else 0


def write_outputs(result: SimResult, out_dir: str | Path, plots: bool = True) -> list[str]:
    """Write timeseries.csv (with its units, timeseries.schema.json), summary.json and the figures
    into ``out_dir``; returns the files written, with the run's flight log (written by the run)
    after summary.json.

    Without matplotlib (the ``plots`` extra) the figures are skipped with a warning that says how
    to get them, and everything else is written.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    result.timeseries.write_csv(out / "timeseries.csv")
    files = ["timeseries.csv", "timeseries.schema.json", "summary.json"]
    if result.flight_log is not None:
        log_path = Path(result.flight_log)
        files.append(log_path.name if log_path.resolve().parent == out.resolve() else str(log_path))
    if plots:
        o = result.options
        files += figures(result.summary, "write_figures", result.timeseries.frame(), out,
                         f"{o.scenario} · {o.controller} · seed {o.seed}", result.summary["acceptance"])
    result.summary["files"] = files
    (out / "summary.json").write_text(json.dumps(result.summary, indent=2, default=json_default) + "\n")
    return files


def figures(summary: dict, name: str, *args) -> list[str]:
    """The files :mod:`rov_hil_app.report.plots`' function ``name`` writes of ``args``; without
    matplotlib none, a warning, and ``summary["figures"]`` saying why (every command's figures)."""
    from rov_hil_app.report import plots  # noqa: PLC0415 — matplotlib itself only inside its functions

    try:
        files = getattr(plots, name)(*args)
    except plots.PlotsUnavailable as exc:
        log.warning("%s; the other outputs are written", exc)
        summary["figures"] = f"not written: {exc}"
        return []
    return [files] if isinstance(files, str) else list(files)


def human_summary(result: SimResult) -> str:
    """A few lines for the terminal."""
    s = result.summary
    m = s["metrics"]
    lines = [
        f"{s['scenario']}{'' if s['reference'] == 'shaped' else ' (' + s['reference'] + ' reference)'} with {s['controller']} on {s['vehicle']} (seed {s['seed']}, {s['duration_s']:.0f} s at "
        f"{s['rate_hz']:.0f} Hz, estimator {s['estimator']}, conditions {s['conditions']}"
        + (f", vary {s['vary']}" if s.get("vary") else "") + ")",
        f"  reached 5 cm / 1° at t = {m['time_to_reach_s']:.2f} s; peak error after 10 s "
        f"{100 * m['peak_position_error_after_10s_m']:.2f} cm, {m['peak_yaw_error_after_10s_deg']:.3f}°",
        f"  RMS position last 10 s {1000 * m['rms_position_last_10s_m']:.2f} mm; peak thrust {m['peak_thrust_N']:.1f} N; "
        f"effort {m['control_effort_N_s']:.0f} N·s; saturated {m['time_saturated_s']:.2f} s",
    ]
    if "rho_final" in m:
        lines.append("  ρ̂ final " + ", ".join(f"{v:.3g}" for v in m["rho_final"]))
    if "rms_estimate_position_m" in m:
        lines.append(f"  estimate RMS: position {1000 * m['rms_estimate_position_m']:.2f} mm, yaw {m['rms_estimate_yaw_deg']:.3f}°")
    lines.append(f"  real-time factor {s['real_time_factor']:.1f}×")
    lines += acceptance_lines(s["acceptance"])
    return "\n".join(lines)


