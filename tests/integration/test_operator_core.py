"""The mode machine inside the control core, against the simulated vehicle (in-process, lockstep).

The MAVLink link and MAVProxy are covered in tests/unit/test_operator_link.py; here the same
requests and stick inputs (contract payloads) drive the real core, controller and plant.
"""

import numpy as np

from rov_hil.contract.messages import OperatorInput, OperatorRequest
from rov_hil.control.factory import make_controller
from rov_hil.supervisor import Mode, ModeMachine, load_operator_config
from rov_hil.control.reference import StationKeeping
from rov_hil_app.hardware import load_backend
from rov_hil.estimation.truth import TruthEstimator
from rov_hil.runtime.core import ControlCore

GCS = 255


class Rig:
    def __init__(self, vehicle, seed=1):
        self.hw = load_backend("inprocess")(vehicle, conditions="paper", seed=seed)
        self.core = ControlCore(vehicle, make_controller("asmc", vehicle), StationKeeping(np.zeros(6)),
                                TruthEstimator(), modes=ModeMachine.from_config(load_operator_config("default")))
        self.hw.configure()
        self.hw.activate()
        self.dt = 1.0 / vehicle.control_rate_hz
        self.k = 0
        self.out = None

    def tick(self, requests=(), sticks=None, n=1):
        for _ in range(n):
            t = self.k * self.dt
            inp = self.hw.read(t, self.dt)
            inp.operator_requests = list(requests)
            inp.gcs_heartbeat_t = t
            if sticks is not None:
                inp.operator_input = [OperatorInput(t_sample=t, axes=np.asarray(sticks, dtype=float), source=GCS)]
            self.out = self.core.update(t, self.dt, inp)
            self.hw.write(t, self.dt, self.out.command)
            self.k += 1
            requests = ()
        return self.out

    @property
    def eta(self):
        return self.hw.plant.eta


def mode(m):
    return OperatorRequest(kind=OperatorRequest.SET_MODE, mode=int(m), source=GCS)


ARM = OperatorRequest(kind=OperatorRequest.ARM, source=GCS)
DISARM = OperatorRequest(kind=OperatorRequest.DISARM, source=GCS)


def test_nothing_arms_by_itself_and_disarmed_is_zero_thrust(vehicle):
    r = Rig(vehicle)
    out = r.tick(sticks=[1, 0, 0, 0], n=200)
    assert out.command.armed == 0 and np.all(out.command.normalized == 0)
    assert np.all(r.hw.thrusters.force == 0)


def test_manual_forward_then_poshold_then_disarm(vehicle):
    r = Rig(vehicle)
    r.tick([mode(Mode.MANUAL)], sticks=[0, 0, 0, 0])
    out = r.tick([ARM], sticks=[0, 0, 0, 0])
    assert out.command.armed == 1 and out.status.mode == int(Mode.MANUAL)
    x0 = r.eta[0]
    r.tick(sticks=[0.5, 0, 0, 0], n=400)  # 2 s of half forward stick
    assert r.eta[0] - x0 > 0.2  # it moved forward
    r.tick([mode(Mode.POSHOLD)], sticks=[0, 0, 0, 0])
    r.tick(sticks=[0, 0, 0, 0], n=400)  # let it brake and settle
    hold = r.eta[:3].copy()
    err = []
    for _ in range(1000):  # 5 s more of holding
        r.tick(sticks=[0, 0, 0, 0])
        err.append(np.linalg.norm(r.eta[:3] - hold))
    assert max(err) <= 0.05, f"POSHOLD drift {max(err):.3f} m"
    out = r.tick([DISARM], sticks=[0, 0, 0, 0])
    assert out.command.armed == 0 and np.all(out.command.normalized == 0)  # the next tick already


def test_poshold_release_no_bounce_back(vehicle):
    r = Rig(vehicle, seed=2)
    r.tick([mode(Mode.POSHOLD)], sticks=[0, 0, 0, 0])
    r.tick([ARM], sticks=[0, 0, 0, 0])
    r.tick(sticks=[0, 0, 0, 0], n=200)
    start = r.eta[:2].copy()
    r.tick(sticks=[0, 1.0, 0, 0], n=600)  # 3 s of full right stick: the setpoint moves right
    released = r.eta[:2].copy()
    assert released[1] - start[1] > 0.3
    r.tick(sticks=[0, 0, 0, 0], n=1000)  # 5 s after release
    assert np.linalg.norm(r.eta[:2] - released) <= 0.05  # stays where released (+ stopping distance)
    assert np.linalg.norm(r.eta[:2] - start) > 0.3  # and never springs back to the old setpoint


def test_gcs_silence_triggers_the_failsafe_action(vehicle):
    r = Rig(vehicle, seed=3)
    r.tick([mode(Mode.MANUAL)], sticks=[0, 0, 0, 0])
    r.tick([ARM], sticks=[0, 0, 0, 0])
    r.tick(sticks=[0, 0, 0, 0], n=20)
    t_last = (r.k - 1) * r.dt
    fired_at = None
    for _ in range(int(6.0 / r.dt)):  # ticks keep coming, heartbeats stop
        t = r.k * r.dt
        inp = r.hw.read(t, r.dt)
        inp.gcs_heartbeat_t = t_last
        inp.operator_input = [OperatorInput(t_sample=t, axes=np.zeros(4), source=GCS)]
        out = r.core.update(t, r.dt, inp)
        r.hw.write(t, r.dt, out.command)
        r.k += 1
        if out.status.failsafe and fired_at is None:
            fired_at = t
            assert out.status.mode == int(Mode.POSHOLD)  # the default FS_GCS action
    assert fired_at is not None
    assert fired_at - t_last <= 5.0 + r.dt + 1e-9


def _forces_through_a_mode_change(vehicle, blend_time_s=None):
    """Half forward stick in MANUAL for 1 s, then POSHOLD: each tick's commanded forces [N] from the
    arming on, and the index of the tick of the change."""
    import dataclasses

    r = Rig(vehicle, seed=5)
    if blend_time_s is not None:
        r.core.modes.settings = dataclasses.replace(r.core.modes.settings, blend_time_s=blend_time_s)
    r.tick([mode(Mode.MANUAL)], sticks=[0, 0, 0, 0])
    forces = [r.tick([ARM], sticks=[0, 0, 0, 0]).command.force.copy()]
    for _ in range(200):
        forces.append(r.tick(sticks=[0.5, 0, 0, 0]).command.force.copy())
    change = len(forces)
    forces.append(r.tick([mode(Mode.POSHOLD)], sticks=[0, 0, 0, 0]).command.force.copy())
    for _ in range(200):
        forces.append(r.tick(sticks=[0, 0, 0, 0]).command.force.copy())
    return np.array(forces), change


def test_a_mode_change_blends_the_thrust_instead_of_stepping_it(vehicle):
    """From MANUAL's open-loop push to POSHOLD's brake the force would jump in one tick; the core
    blends it over the mode machine's blend_time_s, from the force before the change, and the
    arming starts from zero the same way."""
    import dataclasses

    unlimited = dataclasses.replace(vehicle, thrust_slew_n_s=1e6)  # the slew limit would also cut the step
    jump, change = _forces_through_a_mode_change(unlimited, blend_time_s=0.0)
    step_jump = np.abs(np.diff(jump, axis=0))[change - 1].max()
    assert step_jump > 5.0  # [N] without the blend: the change lands on one tick
    forces, change = _forces_through_a_mode_change(vehicle)
    steps = np.abs(np.diff(forces, axis=0)).max(axis=1)
    n = round(Rig(vehicle).core.modes.settings.blend_time_s * vehicle.control_rate_hz)
    # the change's tick moves 1/n of the way (plus the controller's own change of one tick)
    assert steps[change - 1] <= 2.0 * step_jump / n
    assert np.abs(forces[0]).max() <= 2.0 * np.abs(forces[n]).max() / n  # the arming tick: 1/n from zero
    assert steps[: n].max() <= 2.0 * np.abs(forces[n]).max() / n  # and rises over the blend


def test_a_poshold_move_and_release_steps_no_thruster(vehicle):
    """Full right stick for 3 s in POSHOLD, then centred: the setpoint's jerk limit and the blend over
    the release capture keep every thruster's force change small (the acceleration feed-forward
    stepping M·a_brake and the vanishing error gave 14.7 N and 20.8 N in one tick before)."""
    r = Rig(vehicle, seed=2)
    r.tick([mode(Mode.POSHOLD)], sticks=[0, 0, 0, 0])
    r.tick([ARM], sticks=[0, 0, 0, 0])
    r.tick(sticks=[0, 0, 0, 0], n=200)
    forces = [r.out.command.force.copy()]
    for k in range(1600):
        forces.append(r.tick(sticks=[0, 1.0, 0, 0] if k < 600 else [0, 0, 0, 0]).command.force.copy())
    steps = np.abs(np.diff(np.array(forces), axis=0)).max(axis=1)
    assert steps.max() <= 4.0, f"largest one-tick step {steps.max():.2f} N"  # [N] of a thruster's ~50 N
    assert r.out.status.mode == int(Mode.POSHOLD) and r.out.command.armed == 1


def test_a_mode_change_empties_the_controller_s_integral(vehicle):
    """The core tells the controller of a mode change (``on_mode_change``): the integral of the old
    mode's error does not carry over to the new reference; ρ̂, what was learnt of the sea, does."""
    r = Rig(vehicle, seed=3)
    ctrl = r.core.controller
    r.tick([mode(Mode.POSHOLD)], sticks=[0, 0, 0, 0])
    r.tick([ARM], sticks=[0, 0, 0, 0])
    r.tick(sticks=[0, 0, 0, 0], n=400)  # holding against the sea: the integral has taken some of it
    assert np.abs(ctrl.state.xi).max() > 0.0
    rho = ctrl.rho.copy()
    r.tick([mode(Mode.ALT_HOLD)], sticks=[0, 0, 0, 0])  # the mode's first tick: a new reference
    assert r.out.status.mode == int(Mode.ALT_HOLD)
    # emptied, then one tick integrated on the new reference (ALT_HOLD frees x and y: no error there)
    np.testing.assert_array_equal(ctrl.state.xi[:2], 0.0)
    assert np.abs(ctrl.state.xi).max() <= np.abs(r.dt * 0.1)  # at most one tick's worth of a 10 cm error
    np.testing.assert_allclose(ctrl.rho, rho, atol=1.0)  # kept (one tick of adaptation apart)
