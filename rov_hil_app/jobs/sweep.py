"""``rov-hil sweep``: Monte Carlo robustness runs of one scenario, seeds × controllers.

Every run is ``rov-hil sim``'s run (:func:`~rov_hil_app.jobs.simulate.run_simulation`) of one seed
under a :class:`~firmware_sim.variation.Variation` (by default :data:`SWEEP_VARIATION` on top of the
conditions file): the seed perturbs the truth model, the disturbance, the sensors and the start pose,
a pure function of (seed, variation), so each row's ``command`` re-runs it alone with the same numbers.
Every controller flies the same seeds (the same vehicles in the same seas).

The runs go to local worker processes (``concurrent.futures``, one per core) or, with a scheduler
address, to an existing Dask distributed cluster: the same function on the same options, results
streamed back as runs finish. A run that fails is a row with its error, not the end of the sweep.
Dask is imported only then: the vehicle's install does not need it.
"""

from __future__ import annotations

import csv
import json
import logging
import math
import os
import socket
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from firmware_sim.variation import Variation
from rov_hil.errors import ConfigError
from rov_hil_app.jobs.simulate import SimOptions, acceptance_exit_code, run_simulation
from rov_hil_app.report.metrics import position_error
from rov_hil_app.progress import Progress
from rov_hil_app.report.text import json_default

log = logging.getLogger(__name__)

#: What a sweep's seed perturbs beyond the conditions file unless ``--vary`` says otherwise: the
#: start pose, and the sensors' noise and bias levels ±20 % (docs/sweep.md has the whole model).
SWEEP_VARIATION = Variation(noise=0.2, bias=0.2, start_m=0.1, start_tilt_deg=2.0, start_yaw_deg=5.0)

#: the columns of runs.csv before the per-bound verdicts (``pass_<check>``) and after them
COLUMNS = ("seed", "controller", "passed", "peak_error_m", "rms_error_m", "peak_yaw_error_deg",
           "control_effort_N_s", "chattering_N", "time_saturated_s", "peak_thrust_N", "time_to_reach_s",
           "rho0_final", "rho1_final", "rho2_final", "rho0_max", "rho1_max", "rho2_max",
           "rho0_at_max_s", "rho1_at_max_s", "rho2_at_max_s")
TAIL = ("error", "worker", "wall_time_s", "command", "flight_log")
#: what may differ between two sweeps of the same runs: where and how fast a run ran, where its log went
PLACEMENT = ("worker", "wall_time_s", "flight_log")
#: the distributions summary.json and the figures give per controller
DISTRIBUTED = ("peak_error_m", "rms_error_m", "peak_yaw_error_deg", "control_effort_N_s", "chattering_N",
               "time_saturated_s", "rho0_max")
TRACE_HZ = 10.0  # [Hz] the position error a run sends back for the worst-run figure


@dataclass(frozen=True)
class SweepSettings:
    """One sweep: the runs' common options and where they run.

    Attributes
    ----------
    base : SimOptions
        Scenario, vehicle, duration, conditions, variation … of every run (controller and seed are
        set per run).
    controllers : tuple of str
    seed0, runs : int
        The seeds are seed0 … seed0 + runs − 1, each run by every controller.
    scheduler : str or None
        ``tcp://host:port`` of an existing Dask scheduler; None: local worker processes.
    workers : int or None
        Local worker processes (None: one per core).
    connect_timeout_s : float
        [s] how long to try reaching the scheduler.
    worst : int
        Runs per controller whose error vs time the figure shows.
    flight_logs : bool
        Also write each run's flight log, ``DIR/logs/<controller>_seed<seed>.mcap`` (its row's
        ``flight_log``); off by default (docs/sweep.md: a row's ``command`` gives the same run and log).
    """

    base: SimOptions
    controllers: tuple[str, ...] = ("asmc",)
    seed0: int = 0
    runs: int = 1
    scheduler: str | None = None
    workers: int | None = None
    connect_timeout_s: float = 10.0
    worst: int = 3
    flight_logs: bool = False

    def tasks(self) -> list[SimOptions]:
        if self.seed0 + self.runs - 1 > 2**32 - 1:
            raise ConfigError(f"--seed0 {self.seed0} with --runs {self.runs}: the last seed exceeds 2^32 − 1")
        return [replace(self.base, controller=c, seed=s) for s in range(self.seed0, self.seed0 + self.runs)
                for c in self.controllers]


@dataclass
class SweepResult:
    rows: list[dict]
    summary: dict


def run_row(summary: dict) -> dict:
    """The row of one finished run from its ``summary.json`` (the numbers ``rov-hil sim`` reports).

    ``peak_error_m`` and ``rms_error_m`` are what the scenario's acceptance measures: the peak
    position error after 10 s, and the RMS after 15 s on the circle, over the last 10 s otherwise.
    """
    m, checks = summary["metrics"], summary["acceptance"]
    rms_check = next((c for name, c in checks.items() if name.startswith("rms_position")), None)
    rho_final, rho_max = m.get("rho_final", [math.nan] * 3), m.get("rho_peak", [math.nan] * 3)
    rho_at_max = m.get("rho_time_at_max_s", [math.nan] * 3)
    row = {
        "passed": acceptance_exit_code(checks) == 0,
        "peak_error_m": m["peak_position_error_after_10s_m"],
        "rms_error_m": rms_check["measured_m"] if rms_check else math.nan,
        "peak_yaw_error_deg": m["peak_yaw_error_after_10s_deg"],
        "control_effort_N_s": m["control_effort_N_s"],
        "chattering_N": m["chattering_N"],
        "time_saturated_s": m["time_saturated_s"],
        "peak_thrust_N": m["peak_thrust_N"],
        "time_to_reach_s": m["time_to_reach_s"],
        **{f"rho{i}_final": float(v) for i, v in enumerate(rho_final)},
        **{f"rho{i}_max": float(v) for i, v in enumerate(rho_max)},
        **{f"rho{i}_at_max_s": float(v) for i, v in enumerate(rho_at_max)},
    }
    row.update({f"pass_{name}": c["pass"] for name, c in checks.items()})
    return row


def run_one(opts: SimOptions, log_dir: str | None = None) -> tuple[dict, dict | None]:
    """One run, on whichever worker gets it: its row and its position error vs time (10 Hz).

    With ``log_dir`` (a folder the worker can write) the run's flight log goes there as
    ``<controller>_seed<seed>.mcap``. This is where a run's failure becomes its row (``passed``
    false, the error named) instead of the end of the sweep.
    """
    t0 = time.perf_counter()
    row: dict = {"seed": opts.seed, "controller": opts.controller}
    trace = None
    flight_log = None if log_dir is None else str(Path(log_dir) / f"{opts.controller}_seed{opts.seed}.mcap")
    row["flight_log"] = flight_log or ""
    try:
        res = run_simulation(opts, flight_log=flight_log)
        row.update(run_row(res.summary))
        ts = res.timeseries.frame()
        step = max(1, round(res.summary["rate_hz"] / TRACE_HZ))
        trace = {"t": ts["t"][::step].tolist(), "error_m": position_error(ts)[::step].tolist()}
        row["error"] = ""
    except Exception as exc:  # noqa: BLE001 — any failure of one run is reported in its row
        row.update(passed=False, error=f"{type(exc).__name__}: {exc}")
    row["worker"] = f"{socket.gethostname()}:{os.getpid()}"
    row["wall_time_s"] = time.perf_counter() - t0
    return row, trace


def _failed(opts: SimOptions, exc: BaseException) -> tuple[dict, None]:
    """The row of a run whose worker never returned (the process died, the cluster lost it)."""
    return {"seed": opts.seed, "controller": opts.controller, "passed": False,
            "error": f"{type(exc).__name__}: {exc}", "worker": "", "wall_time_s": math.nan}, None


def run_local(tasks: list[SimOptions], workers: int | None = None, log_dir: str | None = None):
    """Yield (options, row, trace) as runs finish on local worker processes (one per core by default).

    ``spawn`` starts each worker as a fresh interpreter, as a Dask worker is, so no state of this
    process (threads, open files, a random generator) leaks into a run.
    """
    import multiprocessing  # noqa: PLC0415
    from concurrent.futures import ProcessPoolExecutor, as_completed  # noqa: PLC0415

    n = min(workers or os.cpu_count() or 1, len(tasks))
    ex = ProcessPoolExecutor(max_workers=n, mp_context=multiprocessing.get_context("spawn"))
    try:
        futures = {ex.submit(run_one, t, log_dir): t for t in tasks}
        for f in as_completed(futures):
            try:
                row, trace = f.result()
            except Exception as exc:  # noqa: BLE001 — the worker process died under this run
                row, trace = _failed(futures[f], exc)
            yield futures[f], row, trace
    finally:
        ex.shutdown(wait=True, cancel_futures=True)


def connect(address: str, connect_timeout_s: float = 10.0):
    """A Dask client of the existing cluster at ``address`` (``tcp://host:port``).

    Raises
    ------
    ConfigError
        Dask distributed is not installed, or no scheduler answers there in time.
    """
    try:
        from distributed import Client  # noqa: PLC0415
    except ImportError:
        raise ConfigError("--scheduler needs Dask distributed: pip install 'rov_hil[sweep]'") from None
    try:
        return Client(address, timeout=connect_timeout_s, set_as_default=False)
    except (OSError, TimeoutError, ValueError, TypeError) as exc:
        raise ConfigError(f"--scheduler {address}: cannot reach a Dask scheduler there ({exc})") from None


def run_dask(tasks: list[SimOptions], client, log_dir: str | None = None):
    """Yield (options, row, trace) as runs finish on the cluster of ``client`` (closed at the end)."""
    from distributed import as_completed  # noqa: PLC0415

    with client:
        futures = client.map(run_one, tasks, [log_dir] * len(tasks), pure=False)
        by_key = {f.key: t for f, t in zip(futures, tasks)}
        try:
            for f in as_completed(futures, loop=client.loop):  # this client's, not a default one
                opts = by_key[f.key]
                try:
                    row, trace = f.result()
                except Exception as exc:  # noqa: BLE001 — the cluster lost the run (a worker died)
                    row, trace = _failed(opts, exc)
                yield opts, row, trace
        finally:
            client.cancel(futures)


def run_sweep(settings: SweepSettings, out_dir: str | Path, plots: bool = True,
              progress: Progress | None = None) -> SweepResult:
    """Run every (seed, controller) of ``settings``, write runs.csv, summary.json and the figures.

    The rows are written in seed, then controller order whatever order the runs finished in; an
    interrupted sweep still writes the rows it has. Each finished run is logged (INFO; a run that
    could not be run: WARNING) and moves ``progress`` (default: the status line on stderr) on by
    its simulated duration.
    """
    from rov_hil_app.cli import sim_command  # noqa: PLC0415 — the command line is the CLI's to spell

    tasks = settings.tasks()
    client = connect(settings.scheduler, settings.connect_timeout_s) if settings.scheduler else None
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)  # once the cluster answered: a refused sweep writes nothing
    log_dir = None
    if settings.flight_logs:
        (out / "logs").mkdir(exist_ok=True)
        log_dir = str((out / "logs").resolve())
    stream = run_dask(tasks, client, log_dir) if client is not None else run_local(tasks, settings.workers, log_dir)
    where = settings.scheduler or f"{min(settings.workers or os.cpu_count() or 1, len(tasks))} local workers"
    log.info("sweep: %s, %s × %d seeds (%d runs) on %s", settings.base.scenario, ", ".join(settings.controllers),
             settings.runs, len(tasks), where)
    duration = settings.base.resolved_duration()
    if progress is None:
        progress = Progress(f"sweep {settings.base.scenario}", duration * len(tasks))
    rows, traces = [], {}
    t0 = time.monotonic()
    try:
        for opts, row, trace in stream:
            row["command"] = sim_command(opts)
            rows.append(row)
            traces[(opts.controller, opts.seed)] = trace
            done = len(rows)
            verdict = ("pass" if row["passed"] else "FAIL") if not row["error"] else f"ERROR {row['error']}"
            numbers = "" if row["error"] else (f" (peak {1000 * row['peak_error_m']:.1f} mm, "
                                               f"RMS {1000 * row['rms_error_m']:.2f} mm)")
            log.log(logging.WARNING if row["error"] else logging.INFO, "[%d/%d] %s seed %d: %s%s", done, len(tasks),
                    opts.controller, opts.seed, verdict, numbers)
            progress.update(done * duration, note=f"{done}/{len(tasks)} runs", force=True)
    finally:
        progress.close()
        order = {c: i for i, c in enumerate(settings.controllers)}
        rows.sort(key=lambda r: (r["seed"], order[r["controller"]]))
        write_rows(rows, out / "runs.csv")
    summary = sweep_summary(rows, settings, time.monotonic() - t0)
    summary["files"] = ["runs.csv", "runs.schema.json", "summary.json"]
    if plots:
        from rov_hil_app.jobs.simulate import figures  # noqa: PLC0415 — matplotlib only when plotting

        summary["files"] += figures(summary, "write_sweep_figures", rows, traces, out, settings.controllers,
                                    DISTRIBUTED, settings.worst,
                                    f"{settings.base.scenario} · {settings.runs} seeds from {settings.seed0}")
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=json_default) + "\n")
    return SweepResult(rows, summary)


#: unit and meaning of each runs.csv column (``runs.schema.json``); ``pass_<check>`` columns: :func:`write_rows`
SCHEMA = {
    "seed": ("1", "the run's seed"), "controller": ("", "asmc, smc or pid"),
    "passed": ("", "every acceptance bound the run reached held (True/False)"),
    "peak_error_m": ("m", "peak position error ‖p − p_d‖ after t = 10 s"),
    "rms_error_m": ("m", "RMS position error of the scenario's window (after 15 s on the circle, else the last 10 s)"),
    "peak_yaw_error_deg": ("deg", "peak yaw error after t = 10 s"),
    "control_effort_N_s": ("N·s", "∫ Σ|u| dt over the run"), "chattering_N": ("N", "total variation of u"),
    "time_saturated_s": ("s", "time with a saturated thruster"), "peak_thrust_N": ("N", "largest |u| of a thruster"),
    "time_to_reach_s": ("s", "first time from which the vehicle stays within 5 cm and 1°"),
    **{f"rho{i}_{k}": (u, f"ρ̂{i} {'at the end' if k == 'final' else 'largest'}")
       for i, u in enumerate(("N", "N/m", "N·s/m")) for k in ("final", "max")},
    "error": ("", "why the run could not be run (empty: it ran)"), "worker": ("", "host:pid that ran it"),
    "wall_time_s": ("s", "wall time of the run"), "command": ("", "the rov-hil sim command line that re-runs it"),
    "flight_log": ("", "the run's flight log (--flight-logs; empty: none written)"),
}


def write_rows(rows: list[dict], path: Path) -> None:
    """runs.csv: one row per run; numbers as Python writes them (round trip exact), a missing one empty.
    Beside it ``runs.schema.json`` gives each column's unit and meaning."""
    from rov_hil.runtime.timeseries import write_schema  # noqa: PLC0415

    checks = sorted({k for r in rows for k in r if k.startswith("pass_")})
    fields = [*COLUMNS, *checks, *TAIL]
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields, restval="")
        w.writeheader()
        w.writerows(rows)
    entries = [{"column": c, "unit": SCHEMA[c][0], "description": SCHEMA[c][1]} if c in SCHEMA else
               {"column": c, "unit": "", "description": f"the bound {c[5:]} held (True/False; empty: not judged)"}
               for c in fields]
    write_schema(path, entries, "one row per (seed, controller) run of a sweep")


def read_rows(path: str | Path) -> list[dict]:
    """runs.csv back as rows of strings (what a comparison of two sweeps reads)."""
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _percentiles(values) -> dict:
    v = np.asarray([x for x in values if isinstance(x, (int, float)) and math.isfinite(x)], dtype=float)
    if v.size == 0:
        return {"n": 0}
    p = np.percentile(v, [5, 50, 95])
    return {"n": int(v.size), "min": float(v.min()), "p5": float(p[0]), "median": float(p[1]), "p95": float(p[2]),
            "max": float(v.max()), "mean": float(v.mean())}


def sweep_summary(rows: list[dict], settings: SweepSettings, wall_s: float) -> dict:
    """summary.json: per controller the pass rate overall and per bound, and percentiles of each metric.

    A bound a run was too short to evaluate (verdict None) counts for neither side of its rate.
    """
    from rov_hil_app.options import vary_spec  # noqa: PLC0415

    per = {}
    for c in settings.controllers:
        mine = [r for r in rows if r["controller"] == c]
        bounds = {}
        for k in sorted({k for r in mine for k in r if k.startswith("pass_")}):
            judged = [r[k] for r in mine if r.get(k) is not None]
            bounds[k[5:]] = {"passed": sum(bool(x) for x in judged), "judged": len(judged),
                             "rate": sum(bool(x) for x in judged) / len(judged) if judged else None}
        worst = max((r for r in mine if not r["error"]), key=lambda r: r["peak_error_m"], default=None)
        per[c] = {
            "runs": len(mine),
            "passed": sum(bool(r["passed"]) for r in mine),
            "pass_rate": sum(bool(r["passed"]) for r in mine) / len(mine) if mine else None,
            "errors": [{"seed": r["seed"], "error": r["error"]} for r in mine if r["error"]],
            "failed_seeds": [r["seed"] for r in mine if not r["passed"]],
            "pass_rate_per_bound": bounds,
            "percentiles": {k: _percentiles(r.get(k) for r in mine) for k in DISTRIBUTED},
            "worst_run": None if worst is None else {"seed": worst["seed"], "peak_error_m": worst["peak_error_m"],
                                                     "command": worst["command"]},
        }
    b = settings.base
    return {
        "scenario": b.scenario, "reference": b.reference, "vehicle": b.vehicle, "duration_s": b.resolved_duration(), "conditions": b.conditions,
        "vary": vary_spec(b.vary), "controllers": list(settings.controllers), "seed0": settings.seed0,
        "runs": settings.runs, "executor": settings.scheduler or "local",
        "workers": sorted({r["worker"] for r in rows if r["worker"]}), "wall_time_s": wall_s,
        "run_time_s": float(np.nansum([r["wall_time_s"] for r in rows])), "per_controller": per,
    }


def format_summary(summary: dict) -> str:
    """A few lines for the terminal: per controller the pass rate and the error percentiles."""
    lines = [f"{summary['scenario']}: {summary['runs']} seeds from {summary['seed0']}"
             + (f", vary {summary['vary']}" if summary["vary"] else "")
             + f" on {summary['executor']} ({len(summary['workers'])} workers, {summary['wall_time_s']:.0f} s)"]
    for c, s in summary["per_controller"].items():
        pk, rm = s["percentiles"]["peak_error_m"], s["percentiles"]["rms_error_m"]
        lines.append(f"  {c}: {s['passed']}/{s['runs']} passed"
                     + (f" (failed seeds {', '.join(map(str, s['failed_seeds']))})" if s["failed_seeds"] else "")
                     + ("" if not pk.get("n") else
                        f"; peak error median {1000 * pk['median']:.1f} mm, p95 {1000 * pk['p95']:.1f} mm, "
                        f"max {1000 * pk['max']:.1f} mm")
                     + ("" if not rm.get("n") else f"; RMS median {1000 * rm['median']:.2f} mm, max {1000 * rm['max']:.2f} mm"))
        for e in s["errors"]:
            lines.append(f"    seed {e['seed']}: {e['error']}")
    return "\n".join(lines)
