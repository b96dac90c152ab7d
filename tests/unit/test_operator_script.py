"""The loop test's scripted operator: a connected, idle ground station on the link's payloads,
on simulated time, cut by the operator faults."""

import numpy as np
import pytest

from firmware_sim.faults import Fault, FaultSchedule
from firmware_sim.operator_script import OperatorScript, OperatorScriptSettings
from rov_hil.contract.messages import GcsHeartbeat, OperatorInput, OperatorRequest

DT = 0.005


def play(script, seconds, dt=DT):
    """(tick time, payload) of every tick of ``seconds``."""
    return [(k * dt, p) for k in range(int(round(seconds / dt))) for p in script.payloads(k * dt)]


def times(sent, tp):
    return [round(t, 6) for t, p in sent if isinstance(p, tp)]


def test_arm_then_poshold_once_then_centred_sticks_at_10_hz_and_a_heartbeat_at_1_hz():
    sent = play(OperatorScript(), 3.0)
    requests = [p for _, p in sent if isinstance(p, OperatorRequest)]
    assert [(r.kind, r.mode, r.source) for r in requests] == [(OperatorRequest.ARM, 0, 255),
                                                              (OperatorRequest.SET_MODE, 16, 255)]
    assert times(sent, OperatorRequest) == [0.1, 0.1]
    assert times(sent, OperatorInput) == [round(0.1 * i, 6) for i in range(30)]
    assert times(sent, GcsHeartbeat) == [0.0, 1.0, 2.0]
    assert all(np.all(p.axes == 0) and p.source == 255 for _, p in sent if isinstance(p, OperatorInput))
    assert all(p.t_sample == t for t, p in sent)  # stamped on the tick: lockstep stays deterministic
    # the link's order within a tick: requests, then sticks, then the heartbeat
    at = [type(p) for t, p in sent if abs(t - 0.1) < 1e-9]
    assert at == [OperatorRequest, OperatorRequest, OperatorInput]


def test_the_faults_cut_heartbeats_and_sticks_for_their_window():
    schedule = FaultSchedule((Fault("gcs_loss", 1.0, 2.0), Fault("pilot_input_loss", 4.0, 1.0)))
    sent = play(OperatorScript(faults=schedule), 6.0)
    assert times(sent, GcsHeartbeat) == [0.0, 3.0, 4.0, 5.0]
    sticks = times(sent, OperatorInput)
    assert max(t for t in sticks if t < 1.0) == 0.9 and min(t for t in sticks if t >= 1.0) == 3.0
    assert not [t for t in sticks if 4.0 <= t < 5.0] and 5.0 in sticks
    assert play(OperatorScript(), 6.0)[-1][0] == sent[-1][0]  # same grid, nothing shifted


def test_a_late_tick_skips_what_it_missed_and_never_bunches():
    script = OperatorScript()
    assert [type(p) for p in script.payloads(0.0)] == [OperatorInput, GcsHeartbeat]
    late = script.payloads(2.55)  # 2.5 s without a tick (a stalled real-time simulator)
    assert [type(p) for p in late] == [OperatorRequest, OperatorRequest, OperatorInput, GcsHeartbeat]
    assert script.payloads(2.56) == [] and [type(p) for p in script.payloads(2.6)] == [OperatorInput]
    assert script.sent == {"OperatorRequest": 2, "OperatorInput": 3, "GcsHeartbeat": 2}


def test_bad_rates_are_refused():
    with pytest.raises(ValueError, match="input_period_s"):
        OperatorScriptSettings(input_period_s=0.0)
