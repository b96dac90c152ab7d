"""A run's figures (tracking error with its bounds, ρ̂ with units), compare's overlay, the CSVs' units."""

import csv
import json

import pytest

from rov_hil.runtime.recorder import read_log
from rov_hil.runtime.timeseries import columns, schema
from rov_hil_app.cli import main
from rov_hil_app.report.plots import RHO_UNITS, _bounds

pytest.importorskip("matplotlib")  # the 'plots' extra; the lean install is tested in test_lean_install.py


def test_the_error_figure_draws_each_scenarios_bounds_where_they_hold():
    acc = {"position_within_5cm_after_10s": {"bound_m": 0.05}, "yaw_within_1deg_after_10s": {"bound_deg": 1.0},
           "rms_position_last_10s": {"bound_m": 0.01}, "estimate_never_bad": {"bound_bad_ticks": 0}}
    pos, yaw = _bounds(acc, 40.0)
    assert [(v, t0, t1) for v, t0, t1, _ in pos] == [(50.0, 10.0, 40.0), (10.0, 30.0, 40.0)]
    assert [(v, t0, t1) for v, t0, t1, _ in yaw] == [(1.0, 10.0, 40.0)]
    pos, yaw = _bounds({"rms_position_after_15s": {"bound_m": 0.02}}, 60.0)
    assert [(v, t0) for v, t0, _, _ in pos] == [(20.0, 15.0)] and yaw == []


def test_sim_writes_the_error_and_rho_figures_and_the_csv_units(tmp_path, capsys):
    assert main(["sim", "--scenario", "circle", "--duration", "1", "--out", str(tmp_path)]) == 0
    for f in ("error.png", "rho.png", "fig3_position.png", "thrust.png"):
        assert (tmp_path / f).stat().st_size > 5000, f
    with open(tmp_path / "timeseries.csv", newline="") as f:
        header = next(csv.reader(f))
    side = json.loads((tmp_path / "timeseries.schema.json").read_text(encoding="utf-8"))
    assert side["file"] == "timeseries.csv" and [c["column"] for c in side["columns"]] == header
    units = {c["column"]: c["unit"] for c in side["columns"]}
    assert (units["x"], units["psi"], units["u3"], units["tau_X"], units["tau_N"]) == ("m", "rad", "N", "N", "N·m")
    assert tuple(units[f"rho{i}"] for i in range(3)) == RHO_UNITS == ("N", "N/m", "N·s/m")
    assert all(c["description"] for c in side["columns"])
    assert "timeseries.schema.json" in json.loads((tmp_path / "summary.json").read_text())["files"]


def test_every_column_has_a_unit_entry_for_any_thruster_count():
    for n in (4, 6, 8):
        assert [c["column"] for c in schema(n)] == columns(n)


def test_compare_writes_the_overlay_of_every_controller(tmp_path, capsys):
    assert main(["compare", "--scenario", "circle", "--duration", "1", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "compare.png").stat().st_size > 10000
    assert all((tmp_path / c / "timeseries.schema.json").exists() for c in ("asmc", "smc", "pid"))
    printed = capsys.readouterr().out
    assert "compare.png" in printed and "flight.mcap" in printed
    for c in ("asmc", "smc", "pid"):  # each controller's run has its flight log, every tick
        summary = json.loads((tmp_path / c / "summary.json").read_text())
        assert "flight.mcap" in summary["files"]
        assert len(read_log(tmp_path / c / "flight.mcap").topic("/control/status")) == summary["ticks"] == 201
    assert main(["compare", "--scenario", "circle", "--duration", "0.5", "--no-plots", "--no-flight-log",
                 "--out", str(tmp_path / "none")]) == 0
    assert not (tmp_path / "none" / "compare.png").exists()
    assert not list((tmp_path / "none").glob("*/flight.mcap"))
