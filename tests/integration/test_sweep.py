"""``rov-hil sweep``: rows that ``rov-hil sim`` reproduces, the same rows on a Dask cluster, bad input refused.

The cluster is what a user would have: ``dask scheduler`` and ``dask worker`` as processes of their
own (started by pid, stopped and reaped at the end), on 127.0.0.1 only, no dashboards.
"""

import io
import json
import logging
import os
import shlex
import socket
import subprocess
import sys
import time
from dataclasses import replace

import psutil
import pytest

from polling import wait_until
from rov_hil_app.cli import _options, build_parser, main, sim_command
from rov_hil_app.jobs.simulate import SimOptions
from rov_hil_app.jobs.sweep import PLACEMENT, SWEEP_VARIATION, SweepSettings, read_rows, run_row, run_sweep
from rov_hil_app.progress import Progress

#: the row's columns a re-run must give bit for bit (what it measured, not where it ran)
MEASURED = ("passed", "peak_error_m", "rms_error_m", "peak_yaw_error_deg", "control_effort_N_s", "chattering_N",
            "time_saturated_s", "peak_thrust_N", "time_to_reach_s", "rho0_final", "rho1_final", "rho2_final",
            "rho0_max", "rho1_max", "rho2_max")

#: [s] a cluster process that does not start or stop within this fails the test
BOUND_S = 60.0


class Recorded(logging.Handler):
    """The sweep's log lines and its status line, kept for a test."""

    def __init__(self, total_s: float):
        super().__init__(logging.INFO)
        self.lines: list[str] = []
        self.status = io.StringIO()
        self.progress = Progress("sweep", total_s, stream=self.status, enabled=True, interval_s=0.0)
        self.logger = logging.getLogger("rov_hil_app.jobs.sweep")

    def emit(self, record):
        self.lines.append(record.getMessage())

    def __enter__(self):
        self._level = self.logger.level
        self.logger.setLevel(logging.INFO)
        self.logger.addHandler(self)
        return self

    def __exit__(self, *exc):
        self.logger.removeHandler(self)
        self.logger.setLevel(self._level)


def rerun(command: str, out) -> dict:
    """Run a row's ``command`` through the CLI; its row from the run's summary.json, as runs.csv writes it."""
    argv = shlex.split(command)
    assert argv[:2] == ["rov-hil", "sim"]
    main(argv[1:] + ["--no-plots", "--out", str(out)])
    return {k: "" if v is None else str(v) for k, v in run_row(json.loads((out / "summary.json").read_text())).items()}


@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory):
    """A small sweep on one local worker process: two controllers on one seed, a thruster failing.

    1.5 s of the circle with the Kalman filter on the simulated sensors: every perturbed term is in
    the runs (the peak after 10 s is not, but a run that reproduces its effort, chattering and ρ̂ bit
    for bit has reproduced its whole trajectory; the slow acceptance sweep compares peaks and RMS).
    """
    out = tmp_path_factory.mktemp("sweep") / "local"
    base = SimOptions(scenario="circle", duration=1.5,
                      vary=replace(SWEEP_VARIATION, thrusters_dead=1, dead_onset_s=(0.5, 1.0)))
    settings = SweepSettings(base=base, controllers=("asmc", "smc"), seed0=4, runs=1, workers=1)
    with Recorded(2 * 1.5) as rec:
        result = run_sweep(settings, out, progress=rec.progress)
    return settings, out, result, rec


def test_a_sweep_row_is_rerun_alone_by_sim_with_the_same_numbers(local_sweep, tmp_path):
    settings, out, result, rec = local_sweep
    assert "1 local workers" in rec.lines[0] and len(rec.lines) == 3 and "seed 4: " in rec.lines[1]
    status = rec.status.getvalue().splitlines()  # one line per finished run, and the last state once more
    assert [x.split(":")[1].split(" s simulated")[0].strip() for x in status] == ["1.5/3.0", "3.0/3.0", "3.0/3.0"]
    assert all("ETA" in x and "2/2 runs" in status[-1] for x in status)
    rows = read_rows(out / "runs.csv")
    assert [(r["seed"], r["controller"], r["error"]) for r in rows] == [("4", "asmc", ""), ("4", "smc", "")]
    units = json.loads((out / "runs.schema.json").read_text(encoding="utf-8"))["columns"]
    assert [c["column"] for c in units] == list(rows[0]) and all(c["description"] for c in units)
    row = rows[0]
    assert float(row["rho0_max"]) > 0 and float(row["control_effort_N_s"]) > 0
    assert row["worker"] and not row["worker"].endswith(f":{os.getpid()}")  # it ran in another process
    assert "thrusters_dead=1" in row["command"] and "--duration 1.5" in row["command"]
    again = rerun(row["command"], tmp_path / "rerun")
    assert {k: row[k] for k in MEASURED} == {k: again[k] for k in MEASURED}
    perturbation = json.loads((tmp_path / "rerun" / "summary.json").read_text())["perturbation"]
    assert len(perturbation["faults"]) == 1 and perturbation["faults"][0].startswith("thruster_dead:")
    assert result.rows[0]["command"] == row["command"]


def test_the_sweep_summary_and_figures(local_sweep):
    settings, out, result, lines = local_sweep
    summary = json.loads((out / "summary.json").read_text())
    asmc = summary["per_controller"]["asmc"]
    assert asmc["runs"] == 1 and asmc["percentiles"]["control_effort_N_s"]["max"] == result.rows[0]["control_effort_N_s"]
    assert asmc["pass_rate_per_bound"]["estimate_never_bad"]["judged"] == 1
    assert asmc["pass_rate_per_bound"]["rms_position_after_15s"]["judged"] == 0  # the run ended at 1.5 s
    assert summary["vary"].endswith("thrusters_dead=1,dead_onset_s=0.5:1.0") and summary["executor"] == "local"
    for f in ("sweep_distributions.png", "sweep_worst_runs.png"):
        assert (out / f).stat().st_size > 5000


def test_the_command_column_is_the_inverse_of_the_sim_options():
    opts = SimOptions(scenario="point-to-point", reference="paper", controller="smc", seed=42, duration=12.25, estimator="truth",
                      conditions="ideal", disturbance=False, rate_hz=150.0, vary=replace(SWEEP_VARIATION, inertia=0.3))
    argv = shlex.split(sim_command(opts))
    assert _options(build_parser().parse_args(argv[1:])) == opts
    assert sim_command(SimOptions(seed=5)) == "rov-hil sim --scenario point-to-point --controller asmc --seed 5"


def test_a_failed_run_is_its_row_not_the_end_of_the_sweep(tmp_path):
    # a vehicle file that does not exist fails every run inside its worker
    base = SimOptions(scenario="circle", duration=0.2, vehicle=str(tmp_path / "no-such-vehicle.toml"))
    result = run_sweep(SweepSettings(base=base, controllers=("asmc", "pid"), runs=1, workers=1), tmp_path / "s",
                       plots=False)
    rows = read_rows(tmp_path / "s" / "runs.csv")
    assert [(r["controller"], r["passed"]) for r in rows] == [("asmc", "False"), ("pid", "False")]
    assert all("no-such-vehicle" in r["error"] for r in rows)
    assert result.summary["per_controller"]["pid"]["errors"][0]["seed"] == 0


def test_flight_logs_are_written_per_run_only_when_asked(tmp_path):
    from rov_hil.runtime.recorder import read_log

    base = SimOptions(scenario="circle", duration=0.5)
    run_sweep(SweepSettings(base=base, controllers=("asmc", "pid"), runs=1, workers=1), tmp_path / "none",
              plots=False)
    assert not (tmp_path / "none" / "logs").exists()
    assert [r["flight_log"] for r in read_rows(tmp_path / "none" / "runs.csv")] == ["", ""]
    run_sweep(SweepSettings(base=base, controllers=("asmc", "pid"), runs=1, workers=1, flight_logs=True),
              tmp_path / "logs", plots=False)
    rows = read_rows(tmp_path / "logs" / "runs.csv")
    for r in rows:
        path = tmp_path / "logs" / "logs" / f"{r['controller']}_seed0.mcap"
        assert r["flight_log"] == str(path.resolve())
        log = read_log(path)
        assert log.complete and len(log.topic("/control/status")) == 101  # every tick of 0.5 s at 200 Hz
        assert log.topic("/tf/estimate")


@pytest.mark.parametrize("args, message", [
    (["--controller", "asmc,lqr"], "argument --controller"),
    (["--controller", "asmc,asmc"], "named twice"),
    (["--runs", "0"], "argument --runs"),
    (["--runs", "-3"], "argument --runs"),
    (["--vary", "inertia=2"], "argument --vary"),
    (["--vary", "wind=3"], "argument --vary"),
    (["--seed0", "-1"], "argument --seed0"),
])
def test_bad_sweep_input_is_one_line_and_exit_2(args, message, tmp_path, capsys):
    argv = ["sweep", "--scenario", "circle", "--runs", "2", *args, "--out", str(tmp_path / "o")]
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()


def test_sim_refuses_a_bad_vary_too(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["sim", "--vary", "start_m=0.1,thrusters_dead=9", "--out", str(tmp_path / "o")])
    assert exc.value.code == 2 and "argument --vary: --vary thrusters_dead: 9 must be ≤ 8" in capsys.readouterr().err


def test_seeds_past_the_range_are_a_configuration_error(tmp_path, capsys):
    assert main(["sweep", "--runs", "2", "--seed0", str(2**32 - 1), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "2^32" in err[0]


def test_sim_and_a_local_sweep_do_not_import_dask():
    code = ("import sys\nfrom rov_hil_app.cli import build_parser\nimport rov_hil_app.jobs.sweep\nbuild_parser()\n"
            "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('dask', 'distributed'))\n"
            "assert not bad, bad\n")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


# --- the same runs on a Dask cluster --------------------------------------------------------------
def _stop(procs) -> None:
    """Terminate by pid, the worker before the scheduler (a nanny stops its worker), kill what is
    left, reap everything."""
    children = []
    for p in procs:
        try:
            children += psutil.Process(p.pid).children(recursive=True)
        except psutil.NoSuchProcess:
            pass
    for p in reversed(procs):  # the worker first, while its scheduler still answers its goodbye
        if p.poll() is None:
            p.terminate()
        try:
            p.wait(BOUND_S)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(BOUND_S)
    for c in children:  # a worker process its nanny did not take down
        try:
            c.kill()
            c.wait(BOUND_S)
        except psutil.NoSuchProcess:
            pass


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """(scheduler address, the worker's nanny pid, the worker pids) of a one-worker cluster on loopback."""
    from distributed import Client

    d = tmp_path_factory.mktemp("dask")
    dask = [sys.executable, "-m", "dask"]  # the environment (PYTHONPATH too) is inherited: this tree's code
    procs = []
    try:
        with open(d / "scheduler.log", "w") as log:
            procs.append(subprocess.Popen(
                [*dask, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                 "--scheduler-file", str(d / "scheduler.json")], stdout=log, stderr=subprocess.STDOUT, cwd=d))
        file = d / "scheduler.json"
        assert wait_until(lambda: file.exists() and file.stat().st_size > 0, BOUND_S, 0.05), (d / "scheduler.log").read_text()
        time.sleep(0.1)  # written in one go: let it close
        address = json.loads(file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        with open(d / "worker.log", "w") as log:
            procs.append(subprocess.Popen(
                [*dask, "worker", address, "--nthreads", "1", "--nworkers", "1", "--no-dashboard",
                 "--host", "127.0.0.1", "--local-directory", str(d / "worker")],
                stdout=log, stderr=subprocess.STDOUT, cwd=d))
        with Client(address, timeout=BOUND_S, set_as_default=False) as client:
            client.wait_for_workers(1, timeout=BOUND_S)
            pids = set(client.run(os.getpid).values())
        yield address, procs[1].pid, pids
    finally:
        _stop(procs)


def test_the_same_sweep_on_a_dask_cluster_gives_the_same_rows_and_ran_on_its_worker(local_sweep, cluster, tmp_path):
    settings, out, local, _ = local_sweep
    address, nanny, worker_pids = cluster
    with Recorded(2 * 1.5) as rec:
        remote = run_sweep(replace(settings, scheduler=address), tmp_path / "dask", plots=False, progress=rec.progress)
    assert address in rec.lines[0] and len(rec.lines) == 3
    a, b = read_rows(out / "runs.csv"), read_rows(tmp_path / "dask" / "runs.csv")
    assert len(b) == 2 and all(r["error"] == "" for r in b)

    def measured(rows):
        return [{k: v for k, v in r.items() if k not in PLACEMENT} for r in rows]

    assert measured(a) == measured(b)  # bit for bit: the CSV holds every float's shortest exact text
    # the runs ran in the cluster's worker process (a child of the worker's nanny), not here
    ran = {int(r["worker"].rpartition(":")[2]) for r in b}
    assert ran <= worker_pids and os.getpid() not in ran
    assert all(nanny in [p.pid for p in psutil.Process(pid).parents()] for pid in ran)
    assert remote.summary["executor"] == address and local.summary["executor"] == "local"


def test_an_unreachable_scheduler_is_one_line_and_exit_2(tmp_path, capsys):
    with socket.socket() as s:  # a loopback port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    code = main(["sweep", "--scenario", "circle", "--runs", "1", "--duration", "0.1", "--scheduler",
                 f"tcp://127.0.0.1:{port}", "--connect-timeout", "0.5", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and f"127.0.0.1:{port}" in err[0] and "cannot reach" in err[0]
    assert not (tmp_path / "o").exists()  # nothing ran, nothing written


@pytest.mark.slow  # 60 runs of a minute's circle each: several minutes on two cores
@pytest.mark.timeout(3600)
def test_acceptance_sweep_every_asmc_run_passes_and_rows_rerun_alone(tmp_path, capsys):
    """``rov-hil sweep --scenario circle --controller asmc,smc,pid --runs 20``: every ASMC run passes,
    and rows re-run with ``rov-hil sim`` (the worst ASMC run, and one of each other controller) give
    the same peak and RMS."""
    out = tmp_path / "sweep"
    assert main(["sweep", "--scenario", "circle", "--controller", "asmc,smc,pid", "--runs", "20", "--out", str(out)]) == 0
    rows = read_rows(out / "runs.csv")
    assert len(rows) == 60 and all(r["error"] == "" for r in rows)
    asmc = [r for r in rows if r["controller"] == "asmc"]
    failed = [(r["seed"], r["peak_error_m"], r["rms_error_m"]) for r in asmc if r["passed"] != "True"]
    assert not failed, failed
    worst = max(asmc, key=lambda r: float(r["peak_error_m"]))
    picks = [worst] + [next(r for r in rows if r["controller"] == c and r["seed"] == "7") for c in ("smc", "pid")]
    for i, r in enumerate(picks):
        again = rerun(r["command"], tmp_path / f"rerun{i}")
        assert (again["peak_error_m"], again["rms_error_m"]) == (r["peak_error_m"], r["rms_error_m"])
