"""The control core's safety policy: disarmed, unhealthy estimate, controller faults."""

import numpy as np
import pytest

from rov_hil.contract.messages import SimTruth, ThrusterStatus
from rov_hil.control.factory import make_controller
from rov_hil.control.reference import StationKeeping
from rov_hil.estimation.truth import TruthEstimator
from rov_hil.runtime.core import ControlCore
from rov_hil.runtime.inputs import Inputs


def make_core(vehicle, eta=None):
    return ControlCore(vehicle, make_controller("asmc", vehicle), StationKeeping(np.zeros(6)), TruthEstimator())


def truth(t, eta=None):
    return SimTruth(t_sample=t, eta=np.array([0.5, 0, 0, 0, 0, 0]) if eta is None else eta, nu=np.zeros(6))


def test_disarmed_means_zero_thrust_whatever_else(vehicle):
    core = make_core(vehicle)
    out = core.update(0.0, 0.005, Inputs(truth=truth(0.0)))
    assert out.command.armed == 0
    assert np.all(out.command.normalized == 0) and np.all(out.command.force == 0)
    core.arm()
    out = core.update(0.005, 0.005, Inputs(truth=truth(0.005)))
    assert out.command.armed == 1 and np.abs(out.command.force).max() > 1.0  # 50 cm off: it pushes
    core.disarm()
    out = core.update(0.010, 0.005, Inputs(truth=truth(0.010)))
    assert out.command.armed == 0 and np.all(out.command.normalized == 0)


def test_bad_estimate_commands_neutral(vehicle):
    core = make_core(vehicle)
    core.arm()
    core.update(0.0, 0.005, Inputs(truth=truth(0.0)))
    out = core.update(1.0, 0.005, Inputs())  # no data for 1 s: past the bad timeout
    assert out.estimate.health == 2 and out.estimate.sensor_age[1] == pytest.approx(1.0)
    assert out.command.armed == 0 and np.all(out.command.normalized == 0)
    assert any("estimate bad" in e for e in out.events)
    assert core.counters.unhealthy_ticks == 1


def test_degraded_estimate_keeps_control_until_its_bad_timeout(vehicle):
    """Late data makes the estimate degraded, not dead: the thrusters keep pushing on the held state
    until the bad timeout, then go neutral; the reason and the age are in the published estimate."""
    core = make_core(vehicle)
    est = core.estimator
    core.arm()
    core.update(0.0, 0.005, Inputs(truth=truth(0.0)))
    t = 0.005
    while t <= est.bad_s + 0.02:
        out = core.update(t, 0.005, Inputs())
        if t <= est.stale_s:
            assert out.estimate.health == 0
        elif t <= est.bad_s:
            assert out.estimate.health == 1 and out.estimate.sensor_flags == 0b111
            assert out.command.armed == 1 and np.abs(out.command.force).max() > 1.0
            assert out.estimate.sensor_age == pytest.approx([t] * 3)
        else:
            assert out.estimate.health == 2 and out.command.armed == 0 and not out.command.normalized.any()
        t = round(t + 0.005, 9)
    assert core.counters.degraded_ticks == round((est.bad_s - est.stale_s) / 0.005)
    assert core.counters.unhealthy_ticks >= 1


def test_no_data_at_all_is_bad_health(vehicle):
    core = make_core(vehicle)
    core.arm()
    out = core.update(0.0, 0.005, Inputs())
    assert out.estimate.health == 2 and np.all(out.command.normalized == 0)


def test_singular_attitude_is_a_counted_fault_not_a_crash(vehicle):
    core = make_core(vehicle)
    core.arm()
    out = core.update(0.0, 0.005, Inputs(truth=truth(0.0, np.array([0, 0, 0, 0, np.pi / 2, 0]))))
    assert np.all(out.command.normalized == 0)
    assert core.counters.controller_faults == 1


def test_thruster_fault_reallocates(vehicle):
    core = make_core(vehicle)
    core.arm()
    out = core.update(0.0, 0.005, Inputs(truth=truth(0.0), thruster_status=ThrusterStatus(healthy_mask=0xFF & ~0b100)))
    assert out.command.force[2] == 0.0
    assert core.counters.reallocations == 1
    assert any("reallocated" in e for e in out.events)


def test_commands_within_limits_for_huge_errors(vehicle):
    core = make_core(vehicle)
    core.arm()
    out = core.update(0.0, 0.005, Inputs(truth=truth(0.0, np.array([50.0, -30, 20, 0.3, -0.3, 3.0]))))
    assert np.all(np.abs(out.command.normalized) <= 1.0)
    assert out.command.force.max() <= vehicle.thrusters.thrust_map.max_forward
    assert out.command.force.min() >= vehicle.thrusters.thrust_map.max_reverse


def _resume(vehicle):
    """Armed 50 cm off station, 1 s without data (bad: neutral), then good data again: the largest
    thruster force per tick from the first good tick on."""
    core = make_core(vehicle)
    core.arm()
    core.update(0.0, 0.005, Inputs(truth=truth(0.0)))
    assert np.abs(core.update(1.0, 0.005, Inputs()).command.force).max() == 0.0  # bad: neutral
    forces, t = [], 1.005
    while t <= 1.7:
        forces.append(np.abs(core.update(t, 0.005, Inputs(truth=truth(t))).command.force).max())
        t = round(t + 0.005, 9)
    return core, np.array(forces), t


def test_thrust_ramps_back_in_after_a_bad_estimate(vehicle):
    """Held neutral on a bad estimate while armed, the vehicle drifted: the first good ticks do not
    command the whole correction at once, the thrust rises linearly over resume_ramp_s."""
    import dataclasses

    _, step, _ = _resume(dataclasses.replace(vehicle, resume_ramp_s=0.0, thrust_slew_n_s=1e6))
    assert step[0] > 15.0  # without the ramp (nor the slew limit): the whole correction on the first tick
    core, forces, t = _resume(vehicle)
    n = round(vehicle.resume_ramp_s / 0.005)
    assert 0.0 < forces[0] <= 0.015 * forces[-1] and np.all(np.diff(forces[:n]) > 0)  # rising, from zero
    assert np.max(np.diff(forces)) <= 0.015 * forces[-1]  # ≤ 1.5 % of the demand a tick
    # then the controller's own thrust: it changes at its own (adaptive) pace, no longer ramped
    assert np.diff(forces[n:]).max() < 0.5 * np.diff(forces[:n]).mean()
    core.disarm()
    core.arm()  # arming from disarmed is not a resume: no ramp
    assert np.abs(core.update(t, 0.005, Inputs(truth=truth(t))).command.force).max() > 0.9 * forces[-1]


def test_thrust_slew_limit_bounds_every_change_while_armed_and_never_delays_neutral(vehicle):
    """Without the ramp, the slew limit alone bounds the first good tick's rise to thrust_slew_n_s·dt
    and counts the ticks it cut; disarming still gives zero thrust on the next tick."""
    import dataclasses

    v = dataclasses.replace(vehicle, resume_ramp_s=0.0)
    core, forces, t = _resume(v)
    step = v.thrust_slew_n_s * 0.005
    assert forces[0] == pytest.approx(step) and np.max(np.abs(np.diff(forces))) <= step + 1e-9
    assert core.counters.slew_limited_ticks >= 3  # the > 15 N correction took several ticks
    assert np.abs(forces[-1]) > 3 * step  # and the whole of it arrived
    core.disarm()
    assert np.all(core.update(t, 0.005, Inputs(truth=truth(t))).command.force == 0.0)


def test_slew_limit_on_floats_equals_the_array_form(rng):
    """The float route of the slew limit against its array form (sign(u)·min(|u|, lim))."""
    from rov_hil.runtime.core import slew_limit

    for _ in range(500):
        u, last = rng.normal(0, 20, 8), rng.normal(0, 20, 8)
        u[rng.uniform(size=8) < 0.1] = 0.0
        step = rng.uniform(0.0, 30.0)
        lim = np.where(u * last > 0.0, np.abs(last) + step, step)
        expected = np.sign(u) * np.minimum(np.abs(u), lim) if np.any(np.abs(u) > lim) else None
        got = slew_limit(u.tolist(), last.tolist(), step)
        if expected is None:
            assert got is None
        else:
            np.testing.assert_array_equal(np.array(got), expected)
