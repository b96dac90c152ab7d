"""``rov-hil``: the command line of the stack.

Subcommands
-----------
sim       the paper's scenarios in one process (the main job; defaults = the paper's conditions)
compare   ASMC, SMC and PID on the same scenario and seed, as a table
sweep     Monte Carlo: many seeds of one scenario and its controllers, on local worker processes or
          on an existing Dask distributed cluster

Further subcommands (vehicle runtime, simulator node, loop tests) register in :data:`COMMANDS` as
``"module:function"`` strings and are imported only when used.

Global options (before the subcommand): ``-v`` / ``-q`` set the level the libraries log at
(:mod:`rov_hil_app.logs`), ``--progress / --no-progress`` the status line of long runs
(:mod:`rov_hil_app.progress`).
"""

from __future__ import annotations

import argparse
import importlib
import shlex
import sys
import tempfile
from pathlib import Path

from rov_hil import __version__
from rov_hil.control.factory import CONTROLLERS
from rov_hil.control.reference import REFERENCE_FORMS, SCENARIOS
from rov_hil.errors import ConfigError
from rov_hil_app import logs, progress as status_line
from rov_hil_app.options import (MAX_DURATION_S, MAX_RATE_HZ, controller_list, fault, number, variation, vary,
                                 vary_spec)
from rov_hil_app.progress import Progress

#: name → "module:add_parser" for subcommands living outside this module
COMMANDS: dict[str, str] = {
    "run": "rov_hil_app.jobs.run:add_run_parser",
    "firmware-sim": "rov_hil_app.jobs.run:add_firmware_sim_parser",
    "sil": "rov_hil_app.jobs.sil:add_parser",
    "driver": "rov_hil_app.jobs.driver:add_parser",
    "link": "rov_hil_app.jobs.link:add_parser",
    "faults": "rov_hil_app.jobs.faults:add_parser",
    "credentials": "rov_hil_app.jobs.credentials:add_parser",
}


def _add_sim_args(p: argparse.ArgumentParser, controller: bool = True, seed: bool = True,
                  variations: bool = False) -> None:
    p.add_argument("--scenario", choices=SCENARIOS, default="point-to-point",
                   help="the paper's experiment to run (default point-to-point; docs/control.md)")
    p.add_argument("--reference", choices=REFERENCE_FORMS, default=REFERENCE_FORMS[0],
                   help="the scenario's reference: shaped (default; an 8 s quintic move, an 8 s blend onto the "
                        "circle) or paper (a step to the target, the circle from t = 0, as the paper prints them)")
    if controller:
        p.add_argument("--controller", choices=CONTROLLERS, default="asmc",
                       help="asmc: the adaptive sliding-mode controller of the paper (default); smc, pid: baselines")
    p.add_argument("--vehicle", default="bluerov2_heavy", help="packaged vehicle name or a TOML path")
    p.add_argument("--duration", type=number(0.0, MAX_DURATION_S), default=None,
                   help=f"[s] 0..{MAX_DURATION_S:g}; default: 40 point-to-point, 60 circle/station")
    if seed:
        p.add_argument("--seed", type=number(0, 2**32 - 1, integer=True), default=0, help="random seed, 0..2^32-1")
    p.add_argument("--adaptation-sign", choices=("corrected", "paper"), default="corrected",
                   help="eq. 21 as corrected or as printed in the paper")
    p.add_argument("--estimator", default="ekf", choices=("ekf", "ukf", "truth"),
                   help="Kalman filter on the simulated arm, IMU and depth sensors (default ekf), or the true state")
    p.add_argument("--conditions", default="paper", help="config/sim/<name>.toml or a path (paper, ideal)")
    p.add_argument("--no-disturbance", action="store_true", help="switch the harmonic disturbance off")
    p.add_argument("--rate", type=number(1.0, MAX_RATE_HZ), default=None,
                   help=f"[Hz] control rate, 1..{MAX_RATE_HZ:g} (default: the vehicle's, 200)")
    p.add_argument("--fault", type=fault, action="append", default=[], metavar="KIND[:TARGET]@ONSET[+DURATION][*MAG]",
                   help="inject a fault in the simulated vehicle (repeatable; docs/faults.md lists the kinds), "
                        "e.g. thruster_dead:3@8, imu_bias@8+5*0.02")
    if variations:
        p.add_argument("--vary", type=vary, action="append", default=[], metavar="KEY=VALUE[,KEY=VALUE...]",
                       help="widen or narrow what the seed perturbs, add start-pose spreads and thruster failures "
                            "(repeatable; docs/sweep.md lists the keys), e.g. inertia=0.3,start_m=0.1,thrusters_dead=1")


def _options(a, base_variation=None):
    from rov_hil_app.jobs.simulate import SimOptions  # noqa: PLC0415

    controller = getattr(a, "controller", "asmc")
    return SimOptions(scenario=a.scenario, reference=a.reference,
                      controller=controller if isinstance(controller, str) else controller[0],
                      vehicle=a.vehicle, duration=a.duration, seed=getattr(a, "seed", 0),
                      adaptation_sign=a.adaptation_sign, estimator=a.estimator, conditions=a.conditions,
                      disturbance=not a.no_disturbance, rate_hz=a.rate, faults=tuple(a.fault),
                      vary=variation(getattr(a, "vary", []), base_variation))


def sim_command(opts) -> str:
    """The ``rov-hil sim`` command line that runs ``opts`` (a :class:`SimOptions`) again: the inverse
    of :func:`_options` (add ``--out DIR`` to keep its outputs)."""
    from rov_hil_app.jobs.simulate import SimOptions  # noqa: PLC0415

    d = SimOptions()
    args = ["rov-hil", "sim", "--scenario", opts.scenario, "--controller", opts.controller, "--seed", str(opts.seed)]
    if opts.reference != d.reference:
        args += ["--reference", opts.reference]
    if opts.vehicle != d.vehicle:
        args += ["--vehicle", str(opts.vehicle)]
    if opts.duration is not None:
        args += ["--duration", repr(float(opts.duration))]
    if opts.adaptation_sign != d.adaptation_sign:
        args += ["--adaptation-sign", opts.adaptation_sign]
    if opts.estimator != d.estimator:
        args += ["--estimator", opts.estimator]
    if opts.conditions != d.conditions:
        args += ["--conditions", str(opts.conditions)]
    if not opts.disturbance:
        args.append("--no-disturbance")
    if opts.rate_hz is not None:
        args += ["--rate", repr(float(opts.rate_hz))]
    from firmware_sim.faults import as_faults  # noqa: PLC0415

    for f in as_faults(opts.faults):
        args += ["--fault", f.label()]
    if spec := vary_spec(opts.vary):
        args += ["--vary", spec]
    return shlex.join(args)


def cmd_sim(a) -> int:
    from rov_hil_app.jobs import simulate  # noqa: PLC0415

    out = Path(a.out) if a.out else Path(tempfile.mkdtemp(prefix=f"rov-hil-{a.scenario}-"))
    opts = _options(a)
    with Progress(f"sim {opts.scenario} · {opts.controller}", opts.resolved_duration()) as progress:
        res = simulate.run_simulation(opts, flight_log=None if a.no_flight_log else out / "flight.mcap",
                                      progress=progress)
    files = simulate.write_outputs(res, out, plots=not a.no_plots)
    print(simulate.human_summary(res))
    print(f"wrote {out}/ ({', '.join(files)})"
          + (f"; figures {res.summary['figures']}" if "figures" in res.summary else ""))
    return simulate.acceptance_exit_code(res.summary["acceptance"])


def cmd_compare(a) -> int:
    from rov_hil_app.jobs.compare import format_table, run_comparison  # noqa: PLC0415

    opts = _options(a)
    with Progress(f"compare {opts.scenario}", opts.resolved_duration() * len(CONTROLLERS)) as progress:
        rows = run_comparison(opts, out_dir=a.out, progress=progress, plots=not a.no_plots,
                              flight_log=not a.no_flight_log)
    print(format_table(rows, a.scenario, a.seed, a.reference))
    if a.out:
        from rov_hil_app.report.plots import INSTALL_HINT, available  # noqa: PLC0415

        drawn = "" if a.no_plots else ", compare.png" if available() else f"; no figure: {INSTALL_HINT}"
        each = "" if a.no_flight_log else " with its flight.mcap"
        print(f"wrote {a.out}/ (one folder per controller{each}{drawn})")
    return 0


def cmd_sweep(a) -> int:
    from rov_hil_app.jobs import sweep  # noqa: PLC0415

    settings = sweep.SweepSettings(base=_options(a, sweep.SWEEP_VARIATION), controllers=tuple(a.controller),
                                   seed0=a.seed0, runs=a.runs, scheduler=a.scheduler, workers=a.workers,
                                   connect_timeout_s=a.connect_timeout, flight_logs=a.flight_logs)
    try:
        result = sweep.run_sweep(settings, a.out, plots=not a.no_plots)
    except KeyboardInterrupt:
        print(f"rov-hil sweep: interrupted; {a.out}/runs.csv has the runs that finished", file=sys.stderr)
        return 130
    print(sweep.format_summary(result.summary))
    print(f"wrote {a.out}/ ({', '.join(result.summary['files'])})"
          + (f"; figures {result.summary['figures']}" if "figures" in result.summary else ""))
    # a run that misses a bound is a result; a run that could not be run is not
    return 1 if any(r["error"] for r in result.rows) else 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="rov-hil", description=__doc__.split("\n\n")[0])
    ap.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    ap.add_argument("-v", "--verbose", action="count", default=0,
                    help="log more: -v information (each finished run of a sweep, a node's stop and health "
                         "changes, the real-time settings granted), -vv debugging")
    ap.add_argument("-q", "--quiet", action="count", default=0, help="log less: errors only")
    ap.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                    help="the status line of a long run (simulated time, real-time factor, ETA) on stderr; "
                         "default: only when stderr is a terminal")
    sub = ap.add_subparsers(dest="command", required=True)
    p = sub.add_parser("sim", help="run a scenario in-process (the main job)")
    _add_sim_args(p, variations=True)
    p.add_argument("--out", default=None, help="output folder (default: a fresh temporary folder)")
    p.add_argument("--no-plots", action="store_true", help="write no figures (faster)")
    p.add_argument("--no-flight-log", action="store_true",
                   help="write no flight log (by default the control node's flight.mcap: every tick, as on the "
                        "vehicle, with Foxglove's frame tree and log)")
    p.set_defaults(func=cmd_sim)
    p = sub.add_parser("compare", help="ASMC vs SMC vs PID on one scenario and seed")
    _add_sim_args(p, controller=False, variations=True)
    p.add_argument("--out", default=None,
                   help="also write each run's outputs under this folder, and compare.png: every controller's "
                        "error and thrust vs time on common axes")
    p.add_argument("--no-plots", action="store_true", help="write no figure (faster)")
    p.add_argument("--no-flight-log", action="store_true",
                   help="with --out, write no flight log per controller (by default each folder has its flight.mcap)")
    p.set_defaults(func=cmd_compare)
    p = sub.add_parser("sweep", help="Monte Carlo robustness runs: seeds × controllers, on local workers or Dask")
    _add_sim_args(p, controller=False, seed=False, variations=True)
    p.add_argument("--controller", type=controller_list, default=("asmc",), metavar="C[,C...]",
                   help=f"controllers to run on every seed, comma-separated from {','.join(CONTROLLERS)} (default asmc)")
    p.add_argument("--runs", type=number(1, 1_000_000, integer=True), required=True, help="seeds per controller, ≥ 1")
    p.add_argument("--seed0", type=number(0, 2**32 - 1, integer=True), default=0,
                   help="first seed (the runs are seeds seed0 .. seed0 + runs − 1)")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="run on this existing Dask distributed scheduler (needs the 'sweep' extra); "
                        "default: local worker processes")
    p.add_argument("--workers", type=number(1, 4096, integer=True), default=None,
                   help="local worker processes (default: one per core)")
    p.add_argument("--connect-timeout", type=number(0.1, 600.0), default=10.0,
                   help="[s] how long to try reaching the Dask scheduler (default 10)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--flight-logs", action="store_true",
                   help="also write each run's flight log to OUT/logs/ (about 13 MB and twice the run's time "
                        "for a 60 s circle; without it, re-run a row with its `rov-hil sim` command for its log)")
    p.add_argument("--no-plots", action="store_true", help="write no figures (faster)")
    p.set_defaults(func=cmd_sweep)
    for name, target in COMMANDS.items():
        module, _, attr = target.partition(":")
        getattr(importlib.import_module(module), attr)(sub)
    return ap


def main(argv: list[str] | None = None) -> int:
    ap = build_parser()
    a = ap.parse_args(argv)
    status_line.DEFAULT_ENABLED = a.progress
    try:
        logs.configure(a.verbose, a.quiet, getattr(a, "log_file", None))
        return int(a.func(a) or 0)
    except ConfigError as exc:
        print(f"rov-hil: configuration error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a path that cannot be written or read, a port that is taken: the user's to fix
        print(f"rov-hil: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
