"""The fault campaign on the loop test (``rov-hil faults``): every kind's row, its reaction and outcome."""

import csv
import json
import math

import numpy as np
import pytest

from rov_hil_app.cli import main
from rov_hil_app.jobs.faults import (CAMPAIGN_KINDS, UNHANDLED, CampaignSettings, assess, failsafe_window,
                                     run_campaign)


def test_a_short_campaign_writes_the_table_and_a_row_reproduces_alone(tmp_path, capsys):
    """One kind, a dead thruster (reported, reallocated), and the reference. The row of a run alone
    with ``rov-hil sil --fault`` has the same numbers."""
    code = main(["faults", "--kinds", "thruster_dead", "--duration", "8", "--onset", "4",
                 "--out", str(tmp_path / "c")])
    out = capsys.readouterr().out
    rows = list(csv.DictReader(open(tmp_path / "c" / "faults.csv")))
    assert [r["fault"] for r in rows] == ["none", "thruster_dead:1@4*0"]
    units = json.loads((tmp_path / "c" / "faults.schema.json").read_text(encoding="utf-8"))["columns"]
    assert [c["column"] for c in units] == list(rows[0]) and all(c["description"] for c in units)
    trace = tmp_path / "c" / "reference" / "firmware_sim_trace.csv"
    header = trace.read_text().splitlines()[0].split(",")
    side = json.loads(trace.with_name("firmware_sim_trace.schema.json").read_text(encoding="utf-8"))
    assert [c["column"] for c in side["columns"]] == header and side["columns"][-1]["unit"] == "N"
    assert code == (0 if all(r["passed"] == "True" for r in rows) else 1)
    dead = rows[1]
    assert "reallocated ×1" in dead["reaction"] and float(dead["detected_after_s"]) <= 0.01
    for r in rows:
        assert r["data_lost"] == "0" and r["spikes"] == "0" and r["armed_at_end"] == "True"
    assert "| `thruster_dead:1@4*0` |" in (tmp_path / "c" / "faults.md").read_text() and "faults.md" in out
    camp = json.loads((tmp_path / "c" / "campaign.json").read_text())
    assert camp["settings"]["onset_s"] == 4.0 and len(camp["rows"]) == 2
    # one row alone: the same fault on the command line of the loop test
    assert main(["sil", "--scenario", "station-keeping", "--duration", "8", "--fault", "thruster_dead:1@4",
                 "--no-plots", "--out", str(tmp_path / "alone")]) in (0, 1)
    alone = json.loads((tmp_path / "alone" / "summary.json").read_text())
    camp_run = json.loads((tmp_path / "c" / "thruster_dead" / "summary.json").read_text())
    assert alone["metrics"] == camp_run["metrics"]
    # a failsafe row's verdict is its reaction: judged on a run where nothing fired, it fails
    ref_dir = tmp_path / "c" / "reference"
    ref = {**json.loads((ref_dir / "summary.json").read_text()),
           "estimator": json.loads((ref_dir / "control_summary.json").read_text())["report"].get("estimator", {})}
    settings = CampaignSettings(duration_s=8.0, onset_s=4.0)
    for kind, why in (("gcs_loss", "failsafe gcs never fired"), ("leak", "failsafe leak never fired"),
                      ("node_kill", "driver was not killed")):
        row = assess(settings.fault(kind), ref_dir, ref, settings, ref)
        assert not row["passed"] and why in row["reaction"], row


def test_a_pilot_input_loss_row_in_process(vehicle):
    """The operator row's chain without process start-up (a cheap stand-in for the campaign's
    ``rov-hil sil`` run): the simulator node plays the scripted operator over Zenoh, the fault cuts
    its sticks, and the control node's real mode machine (default operator config) raises FS_PILOT
    on the tick the campaign's window allows, keeps POSHOLD and the arming, and clears it when the
    sticks come back. Lockstep: the tick is exact."""
    from firmware_sim.faults import Fault, FaultSchedule
    from firmware_sim.operator_script import OperatorScript
    from rov_hil.control.factory import make_controller
    from rov_hil.control.reference import make_reference
    from rov_hil.estimation.truth import TruthEstimator
    from rov_hil.runtime.core import ControlCore
    from rov_hil.supervisor import Failsafe, Mode, ModeMachine, load_operator_config
    from rov_hil_app.jobs.faults import failsafe_window
    from test_sil_node import DT, run_pair

    fault = Fault("pilot_input_loss", 0.2, 3.0)
    ticks = int(round(3.3 / DT))
    core = ControlCore(vehicle, make_controller("asmc", vehicle), make_reference("station-keeping", start=np.zeros(6)),
                       TruthEstimator(stale_s=2.5 * DT), modes=ModeMachine.from_config(load_operator_config("default")))
    report, sim_report, _, statuses = run_pair(vehicle, core, lambda link, session: link, arm=False, ticks=ticks,
                                               operator=OperatorScript(faults=FaultSchedule((fault,))))
    assert report.ticks == ticks and report.dropped_inputs == {}
    assert sim_report.operator_sent == {"OperatorRequest": 2, "OperatorInput": 3, "GcsHeartbeat": 4}
    t = np.array([s.t_sample for s in statuses])
    pilot = np.array([bool(s.failsafe & Failsafe.PILOT_INPUT) for s in statuses])
    armed = np.array([s.armed for s in statuses])
    modes = np.array([s.mode for s in statuses])
    assert not armed[t < 0.1].any() and armed[t >= 0.1].all()  # armed by the script's request, never by itself
    assert (modes[t >= 0.1] == Mode.POSHOLD).all()  # the failsafe's action (neutral sticks) keeps the mode
    k = int(np.argmax(pilot))
    lo, hi, mode = failsafe_window("pilot_input_loss")
    assert mode == Mode.POSHOLD and lo < t[k] - fault.onset_s <= hi + 1e-9, t[k]
    assert t[k] == pytest.approx(3.105)  # the last sticks at 0.1 s, then 3 s of silence and one tick
    assert pilot[t >= t[k]][t[t >= t[k]] < fault.end_s].all() and not pilot[t >= fault.end_s].any()
    assert not (np.array([s.failsafe for s in statuses]) & ~int(Failsafe.PILOT_INPUT)).any()  # the GCS is heard


def test_an_unknown_kind_is_one_line_and_exit_2(tmp_path, capsys):
    assert main(["faults", "--kinds", "thruster_dead,gremlins", "--out", str(tmp_path / "c")]) == 2
    assert "gremlins" in capsys.readouterr().err and not (tmp_path / "c").exists()


@pytest.mark.slow
@pytest.mark.timeout(3600)
def test_the_whole_campaign(tmp_path):
    """Every kind in the loop test: each row has no thrust spike, loses nothing from the log and
    passes its bounds (for the failsafe and node-kill kinds: their reaction), except the kinds the
    stack does not handle (docs/faults.md has the measured table); those must still fail, or the
    list is out of date. The load's row and the reference on wall clocks beside it are not held to
    the verdict: on a shared host the host's own stalls decide it (docs/faults.md); they must still
    lose nothing and end armed. The node kill runs on wall clocks too, but its verdict is its
    reaction (neutral commands, the ESCs stopped), which the host's stalls do not decide: it must pass."""
    assert {"can_frame_loss", "can_bus_off", "cpu_overload", "gcs_loss", "pilot_input_loss", "node_kill",
            "leak"} <= set(CAMPAIGN_KINDS)
    rows = run_campaign(CAMPAIGN_KINDS, CampaignSettings(), tmp_path)
    assert len(rows) == len(CAMPAIGN_KINDS) + 2 >= 31  # with the reference on wall clocks
    for r in rows:
        assert r["data_lost"] == 0, r
        if r["fault"].startswith(("cpu_overload", "none (real time)")):
            assert r["armed_at_end"], r
            continue
        assert r["passed"] != r["fault"].startswith(UNHANDLED), r
    # the mode machine's failsafes are rows too, each judged on its own reaction, in its window
    by_kind = {r["fault"].split("@")[0].split(":")[0]: r for r in rows}
    for kind, mode in (("gcs_loss", "POSHOLD"), ("pilot_input_loss", "POSHOLD"), ("leak", "SURFACE")):
        lo, hi, expected = failsafe_window(kind)
        r = by_kind[kind]
        assert expected.name == mode and lo < r["detected_after_s"] <= hi + 1e-9, r
        assert f"{mode} from +" in r["reaction"] and r["armed_at_end"], r
    assert by_kind["leak"]["detected_after_s"] <= 0.2 + 1e-9  # within one detector period
    assert "neutral commands from" in by_kind["node_kill"]["reaction"] and by_kind["node_kill"]["passed"]
    off = by_kind["can_bus_off"]  # every ESC reported failed, the estimate bad: neutral, then back
    assert "thruster status 00000000" in off["reaction"] and "estimate bad: neutral" in off["reaction"], off


@pytest.mark.parametrize("argv,message", [
    (["sim", "--fault", "gcs_loss@1"], "acts on the loop test's operator"),
    (["sim", "--fault", "cpu_overload@1+1"], "needs rov-hil sil --realtime"),
    (["sil", "--fault", "node_kill:driver@1"], "needs --realtime"),
    (["sil", "--realtime", "--fault", "node_kill:driver@1"], "only with --bus"),
    (["sil", "--realtime", "--gcs", "udpin:127.0.0.1:14550", "--fault", "pilot_input_loss@1"], "cannot both be"),
])
def test_an_operator_or_node_fault_where_it_cannot_act_is_one_line_and_exit_2(tmp_path, capsys, argv, message):
    out = tmp_path / "run"
    assert main([*argv, "--scenario", "station-keeping", "--duration", "2", "--no-plots", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1 and not (out / "firmware_sim.toml").exists()


def test_each_row_runs_where_its_fault_acts_and_a_row_on_wall_clocks_brings_the_real_time_reference():
    """The bus faults on the simulated CAN bus for the transport faults' 4 s, a silent ESC to the end;
    the failsafe kinds with the scripted operator in lockstep; the driver kill (on the CAN bus) and
    the load on wall clocks: either brings the reference on wall clocks, which runs as the lockstep one
    does but in real time."""
    s = CampaignSettings()
    opts = {k: s.run_options(s.fault(k)) for k in CAMPAIGN_KINDS}
    assert [k for k, o in opts.items() if o["realtime"]] == ["cpu_overload", "node_kill"]
    assert {k for k, o in opts.items() if o["bus"] == "can"} == {"can_bus_off", "can_frame_loss", "esc_silent",
                                                                  "node_kill"}
    assert {k for k, o in opts.items() if o["operator_script"]} == {"gcs_loss", "leak", "pilot_input_loss"}
    assert s.fault("can_bus_off").end_s == s.onset_s + s.fault_duration_s and math.isinf(s.fault("esc_silent").end_s)
    assert s.fault("cpu_overload").end_s == s.onset_s + s.fault_duration_s
    assert s.fault("node_kill").label() == f"node_kill:driver@{s.onset_s:g}*0"
    assert s.run_options(None) == {"bus": None, "realtime": False, "operator_script": False}
    assert s.run_options(None, realtime=True) == {"bus": None, "realtime": True, "operator_script": False}
