"""``rov-hil sweep`` on local worker processes: rows that ``rov-hil sim`` reproduces, bad input refused."""

import json
import math
import shlex
import subprocess
import sys
from dataclasses import replace

import pytest

from rov_hil_app.cli import _options, build_parser, main, sim_command
from rov_hil_app.jobs.simulate import SimOptions
from rov_hil_app.jobs.sweep import SWEEP_VARIATION, SweepSettings, read_rows, run_row, run_sweep

#: the row's columns a re-run must give bit for bit (what it measured, not where it ran)
MEASURED = ("passed", "peak_error_m", "rms_error_m", "peak_yaw_error_deg", "control_effort_N_s", "chattering_N",
            "time_saturated_s", "peak_thrust_N", "time_to_reach_s", "rho0_final", "rho1_final", "rho2_final",
            "rho0_max", "rho1_max", "rho2_max")


def rerun(command: str, out) -> dict:
    """Run a row's ``command`` through the CLI; its row from the run's summary.json, as runs.csv writes it."""
    argv = shlex.split(command)
    assert argv[:2] == ["rov-hil", "sim"]
    main(argv[1:] + ["--no-plots", "--out", str(out)])
    return {k: "" if v is None else str(v) for k, v in run_row(json.loads((out / "summary.json").read_text())).items()}


def test_a_sweep_row_is_rerun_alone_by_sim_with_the_same_numbers(tmp_path, capsys):
    # 10.5 s of the circle on the true state: long enough for the peak after 10 s, cheap enough for the
    # default suite (the estimator's runs reproduce too: the Dask test and the slow acceptance sweep)
    base = SimOptions(scenario="circle", duration=10.5, estimator="truth",
                      vary=replace(SWEEP_VARIATION, thrusters_dead=1, dead_onset_s=(9.0, 10.0)))
    settings = SweepSettings(base=base, controllers=("asmc",), seed0=3, runs=1, workers=1)
    lines = []
    result = run_sweep(settings, tmp_path / "sweep", progress=lines.append)
    assert "1 local workers" in lines[0] and lines[-1].startswith("[1/1] asmc seed 3:") and "ETA" in lines[-1]
    (row,) = read_rows(tmp_path / "sweep" / "runs.csv")
    assert row["error"] == "" and row["seed"] == "3" and row["controller"] == "asmc"
    assert math.isfinite(float(row["peak_error_m"])) and float(row["rho0_max"]) > 0
    assert row["worker"] and not row["worker"].endswith(f":{__import__('os').getpid()}")  # another process
    assert "thrusters_dead=1" in row["command"] and "--estimator truth" in row["command"]
    again = rerun(row["command"], tmp_path / "rerun")
    assert {k: row[k] for k in MEASURED} == {k: again[k] for k in MEASURED}
    summary = json.loads((tmp_path / "sweep" / "summary.json").read_text())
    asmc = summary["per_controller"]["asmc"]
    assert asmc["runs"] == 1 and asmc["percentiles"]["peak_error_m"]["max"] == float(row["peak_error_m"])
    assert asmc["pass_rate_per_bound"]["position_within_5cm_after_10s"]["judged"] == 1
    assert asmc["pass_rate_per_bound"]["rms_position_after_15s"]["judged"] == 0  # the run ended at 10.5 s
    for f in ("sweep_distributions.png", "sweep_worst_runs.png"):
        assert (tmp_path / "sweep" / f).stat().st_size > 5000
    assert result.rows[0]["command"] == row["command"]


def test_the_command_column_is_the_inverse_of_the_sim_options():
    opts = SimOptions(scenario="point-to-point", controller="smc", seed=42, duration=12.25, estimator="truth",
                      conditions="ideal", disturbance=False, rate_hz=150.0, vary=replace(SWEEP_VARIATION, inertia=0.3))
    argv = shlex.split(sim_command(opts))
    assert _options(build_parser().parse_args(argv[1:])) == opts
    assert sim_command(SimOptions(seed=5)) == "rov-hil sim --scenario point-to-point --controller asmc --seed 5"


def test_a_failed_run_is_its_row_not_the_end_of_the_sweep(tmp_path):
    # a vehicle file that does not exist fails every run inside its worker
    base = SimOptions(scenario="circle", duration=0.2, vehicle=str(tmp_path / "no-such-vehicle.toml"))
    result = run_sweep(SweepSettings(base=base, controllers=("asmc", "pid"), runs=1, workers=1), tmp_path / "s",
                       plots=False, progress=lambda s: None)
    rows = read_rows(tmp_path / "s" / "runs.csv")
    assert [(r["controller"], r["passed"]) for r in rows] == [("asmc", "False"), ("pid", "False")]
    assert all("no-such-vehicle" in r["error"] for r in rows)
    assert result.summary["per_controller"]["pid"]["errors"][0]["seed"] == 0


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


def test_seeds_past_the_range_are_a_configuration_error(tmp_path, capsys):
    assert main(["sweep", "--runs", "2", "--seed0", str(2**32 - 1), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "2^32" in err[0]


def test_sim_and_a_local_sweep_do_not_import_dask():
    code = ("import sys\nfrom rov_hil_app.cli import build_parser\nimport rov_hil_app.jobs.sweep\nbuild_parser()\n"
            "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('dask', 'distributed'))\n"
            "assert not bad, bad\n")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


@pytest.mark.slow  # 60 runs of a minute's circle each: several minutes on two cores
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
