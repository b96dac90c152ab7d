"""`rov-hil sil --bus can --can-log FILE` from the command line: the drivers in the loop, the log
decoded with the dronecan package matches the commanded thrust tick by tick."""

import json
import time

import numpy as np

from flight_checks import foxglove_view
from rov_hil_app.cli import main
from rov_hil.runtime.recorder import read_log
from rov_hil.runtime.timeseries import read_csv


def test_cli_sil_bus_can_writes_outputs_and_a_matching_can_log(tmp_path, capsys):
    from rov_hil_app.jobs.sil_bus import command_log_matches

    out = tmp_path / "run"
    log = tmp_path / "bus.log"
    started_ns = time.time_ns()
    assert main(["sil", "--scenario", "station-keeping", "--bus", "can", "--duration", "4", "--estimator", "truth",
                 "--no-plots", "--can-log", str(log), "--out", str(out)]) == 0
    assert "CAN log" in capsys.readouterr().out
    ts = read_csv(out / "timeseries.csv")
    assert len(ts["t"]) == 801 and not np.isnan(ts["x"]).any()
    summary = json.loads((out / "summary.json").read_text())
    assert "bus" in summary
    lines = log.read_text().splitlines()
    assert lines and all(ln.startswith("(") for ln in lines[:10])  # candump format: (time) channel id#data
    from rov_hil.config import load_vehicle

    report = command_log_matches(log, ts, 200.0, load_vehicle().thrusters.thrust_map)
    assert report["ticks"] == len(ts["t"]) and report["matched"] == report["ticks"], report
    # the control node's flight log, as in every loop test: closed, every tick, Foxglove's channels
    flight = read_log(out / "flight.mcap")
    assert flight.complete and len(flight.topic("/control/loop")) == summary["ticks"]
    view = foxglove_view(out / "flight.mcap", started_ns)
    assert len(view["log_times"]["/tf/truth"]) == summary["ticks"]
