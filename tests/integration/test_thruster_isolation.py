"""A thruster mounted backwards, in the closed loop: found by the residual check, dropped, no runaway.

The in-process simulated vehicle keeps station on its true state (the paper's model error and
disturbance); thruster 1's thrust is reversed from t = 1 s. With the check (the default) the core
isolates thruster 1 within half a second and the vehicle stays within a few centimetres of the station
with no thrust spike; with the check off the same run runs away. Under the operator's mode machine
(POSHOLD, a ground station's inputs as in the leak failsafe's test) the isolated thruster raises the
thruster failsafe as a dead one would.
"""

import dataclasses

import numpy as np

from firmware_sim.faults import Fault
from rov_hil.contract.messages import OperatorRequest
from rov_hil.runtime.assembly import CoreSpec, build_core
from rov_hil.runtime.node import run_in_process
from rov_hil.supervisor import Failsafe, Mode
from rov_hil_app.hardware import load_backend
from test_leak_failsafe import GCS, GcsAtTheLink

ONSET = 1.0  # [s]


def keep_station_with_a_reversed_thruster(vehicle, duration=2.5, seed=0):
    eta0 = np.zeros(6)
    core = build_core(CoreSpec(scenario="station-keeping", estimator="truth"), vehicle, eta0)
    sim = load_backend("inprocess")(vehicle, conditions="paper", seed=seed, eta0=eta0,
                                    faults=(Fault("thruster_reversed", ONSET, target=1),))
    rows = []

    def on_tick(k, t, inputs, out):
        rows.append((t, np.linalg.norm(sim.plant.eta[:3] - eta0[:3]), np.abs(out.command.force), out.command.armed))

    run_in_process(core, sim, vehicle.control_rate_hz, duration, on_tick=on_tick)
    t = np.array([r[0] for r in rows])
    dev = np.array([r[1] for r in rows])
    u = np.array([r[2] for r in rows])
    rise = np.max(u[1:] - u[:-1], axis=1)
    return core, t, dev, rise, [r[3] for r in rows]


def test_a_reversed_thruster_is_isolated_and_the_vehicle_holds_station(vehicle):
    core, t, dev, rise, armed = keep_station_with_a_reversed_thruster(vehicle)
    (t_found, k, gain), = core.counters.isolations
    assert k == 1 and 0.0 < t_found - ONSET < 0.5 and gain < -1.5
    assert not core.allocator.healthy[1] and core.healthy_mask == 0xFF & ~0b10
    assert core.isolation.report()["isolated"] == [1]
    after = t >= ONSET
    assert dev[after].max() < 0.10  # [m] (4.7 cm; without the check 43 cm by the end, below)
    assert rise[after[1:]].max() < 10.0  # [N] no spike as the others take its share
    assert all(armed)


def test_without_the_check_the_same_run_runs_away(vehicle):
    raw = {**vehicle.raw, "control": {**vehicle.raw["control"], "isolation": {"enabled": False}}}
    core, t, dev, rise, _ = keep_station_with_a_reversed_thruster(dataclasses.replace(vehicle, raw=raw))
    assert core.isolation is None and core.counters.isolations == []
    assert dev[-1] > 0.25  # [m]


def test_under_the_mode_machine_the_isolated_thruster_raises_the_thruster_failsafe(vehicle):
    eta0 = np.array([0.0, 0.0, 2.0, 0.0, 0.0, 0.0])
    core = build_core(CoreSpec(scenario="station-keeping", estimator="truth", operator="default"), vehicle, eta0)
    sim = load_backend("inprocess")(vehicle, conditions="paper", seed=4, eta0=eta0,
                                    faults=(Fault("thruster_reversed", 1.5, target=1),))
    hw = GcsAtTheLink(sim, {10: [OperatorRequest(seq=1, kind=OperatorRequest.SET_MODE, mode=int(Mode.POSHOLD),
                                                 source=GCS)],
                            11: [OperatorRequest(seq=2, kind=OperatorRequest.ARM, source=GCS)]})
    rows = []
    run_in_process(core, hw, vehicle.control_rate_hz, 3.5, arm=False, on_tick=lambda k, t, inputs, out: rows.append(
        (t, out.status.failsafe, out.status.armed, np.linalg.norm(sim.plant.eta[:3] - eta0[:3]))))
    (t_found, k, _), = core.counters.isolations
    assert k == 1 and 1.5 < t_found < 2.0
    flagged = [t for t, bits, _, _ in rows if bits & Failsafe.THRUSTER]
    assert flagged and flagged[0] > t_found  # after the failsafe's own timeout, as for a dead thruster
    assert rows[-1][2] == 1 and max(r[3] for r in rows if r[0] >= 1.5) < 0.10  # armed, holding station
