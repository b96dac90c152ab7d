"""``rov-hil sil`` in lockstep: two processes over Zenoh give the same run as ``rov-hil sim``.

The control node (``rov-hil run``) and the simulated vehicle (``rov-hil firmware-sim``) are separate
processes on 127.0.0.1 with multicast scouting off; the true-state columns of their
``timeseries.csv`` come from ``sim/truth``. Every child is bounded and reaped by the launcher.
"""

import json
import time

import numpy as np
import pytest

from rov_hil_app.cli import main
from rov_hil.runtime.recorder import read_log
from rov_hil.runtime.timeseries import POSE, VEL, read_csv
from flight_checks import foxglove_view

TRUE_STATE = POSE + [f"{c}_true" for c in VEL] + [f"u{i}" for i in range(1, 9)]


def run_both(tmp_path, duration, seed, extra=(), progress=False):
    sim_out, sil_out = tmp_path / "sim", tmp_path / "sil"
    common = ["--scenario", "circle", "--duration", str(duration), "--seed", str(seed), *extra]
    status = ["--progress"] if progress else []  # the status line's hooks in both loops: the same run
    assert main([*status, "sim", *common, "--no-plots", "--out", str(sim_out)]) == 0
    plots = ["--no-plots"] if duration > 20 else []
    assert main([*status, "sil", *common, "--out", str(sil_out), *plots]) == 0  # the default estimator: ekf
    return sim_out, sil_out


def assert_same_run(sim_out, sil_out, duration):
    a, b = read_csv(sim_out / "timeseries.csv"), read_csv(sil_out / "timeseries.csv")
    assert len(a["t"]) == len(b["t"]) == int(round(duration * 200)) + 1
    assert np.array_equal(a["t"], b["t"])
    for c in TRUE_STATE:
        assert not np.isnan(b[c]).any(), c
        assert np.max(np.abs(a[c] - b[c])) <= 1e-9, c
    s = json.loads((sil_out / "summary.json").read_text())
    assert s["mode"] == "lockstep" and s["ticks"] == len(a["t"])
    assert s["loop"]["overruns"] == 0 and s["simulator"]["late_commands"] == 0
    assert s["dropped_inputs"] == {} and s["simulator"]["dropped_commands"] == {}
    ref = json.loads((sim_out / "summary.json").read_text())
    assert s["acceptance"].keys() == ref["acceptance"].keys()
    for k, c in ref["acceptance"].items():
        assert s["acceptance"][k]["pass"] == c["pass"], k
    return s


def test_sil_lockstep_circle_equals_sim(tmp_path, capsys):
    duration = 10.0
    started_ns = time.time_ns()
    sim_out, sil_out = run_both(tmp_path, duration, seed=3, progress=True)
    s = assert_same_run(sim_out, sil_out, duration)
    captured = capsys.readouterr()
    assert "sil lockstep: circle with asmc" in captured.out
    # both status lines ran, the loop test's fed by the simulator's progress lines
    assert "sim circle · asmc: 10.0/10.0 s simulated" in captured.err
    sil_status = [x for x in captured.err.splitlines() if x.startswith("sil circle · asmc: ")]
    done = [float(x.split(": ")[1].split("/")[0]) for x in sil_status]
    assert len(done) >= 2 and done == sorted(done) and 0.0 < done[-1] <= duration
    for f in ("fig3_position.png", "fig6_plane.png", "error.png", "thrust.png", "rho.png"):
        assert (sil_out / f).stat().st_size > 5000
    # the flight log of the control node holds every tick, closed with its footer
    log = read_log(sil_out / "flight.mcap")
    assert log.complete
    assert [r["ticks"] for r in log.topic("/control/loop")] == list(range(1, s["ticks"] + 1))
    assert len(log.topic("/state/estimate")) == len(log.topic("/actuator/thrusters/cmd")) == s["ticks"]
    assert log.metadata["rov_hil"]["clock"] == "lockstep"
    # log times on the wall clock, the lockstep time in the messages: t_tick is the timeseries' t
    view = foxglove_view(sil_out / "flight.mcap", started_ns)
    assert np.array_equal(log.column("/control/loop", "t_tick"), read_csv(sil_out / "timeseries.csv")["t"])
    assert len(view["log_times"]["/tf/truth"]) == len(view["log_times"]["/tf/reference"]) == s["ticks"]
    assert log.topic("/log")[0]["message"].startswith("t=0.000 s: first tick")


@pytest.mark.slow
def test_sil_lockstep_full_circle_equals_sim(tmp_path):
    """The acceptance run: the paper's 60 s circle."""
    sim_out, sil_out = run_both(tmp_path, 60.0, seed=0)
    s = assert_same_run(sim_out, sil_out, 60.0)
    assert all(c["pass"] for c in s["acceptance"].values()), s["acceptance"]
    assert s["wall_time_total_s"] < 60.0, f"with process start-up {s['wall_time_total_s']:.1f} s for 60 s"


def test_a_control_node_that_fails_at_start_ends_the_run_at_once(tmp_path, monkeypatch):
    """The simulator would wait START_TIMEOUT (60 s) for a peer that is gone: the launcher sees the
    failure, stops the simulator by pid and names the failing node's refusal."""
    from rov_hil_app.jobs import sil

    write = sil.SilLauncher.write_configs

    def write_broken_control(self):
        write(self)
        text = self.paths.control_config.read_text()
        assert text.count('reference = "shaped"') == 1
        self.paths.control_config.write_text(text.replace('reference = "shaped"', 'reference = "sideways"'))

    monkeypatch.setattr(sil.SilLauncher, "write_configs", write_broken_control)
    t0 = time.monotonic()
    with pytest.raises(sil.SilError) as refused:
        sil.run_sil(sil.SilOptions(scenario="circle", duration=2.0), tmp_path / "sil")
    elapsed = time.monotonic() - t0
    assert refused.value.code == 2 and refused.value.args[0].startswith("control: ")
    assert "sideways" in refused.value.args[0]  # the node's own one-line refusal
    assert elapsed < sil.START_TIMEOUT  # bounded by start-up and the grace, not by the simulator's wait
    assert sil.FAILURE_GRACE < sil.START_TIMEOUT / 4
