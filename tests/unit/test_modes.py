"""Mode / arming / failsafe state machine (rov_hil.supervisor)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from rov_hil.contract.messages import LeakStatus, OperatorInput, OperatorRequest, Setpoint
from rov_hil.supervisor import (
    mode_parameters,
    CLOSED_LOOP,
    OFF,
    OPEN_LOOP,
    Action,
    Failsafe,
    FailsafeRule,
    FailsafeSettings,
    LeakRule,
    Mode,
    ModeMachine,
    ModeSettings,
    OverrunRule,
    TickInputs,
    load_operator_config,
    shape_sticks,
)
from rov_hil.errors import ConfigError

DT = 0.005  # [s] 200 Hz
GCS = 255


def arm(source=GCS, seq=1):
    return OperatorRequest(seq=seq, kind=OperatorRequest.ARM, source=source)


def disarm(source=GCS, seq=2):
    return OperatorRequest(seq=seq, kind=OperatorRequest.DISARM, source=source)


def set_mode(mode, source=GCS, seq=3):
    return OperatorRequest(seq=seq, kind=OperatorRequest.SET_MODE, mode=int(mode), source=source)


def sticks(x=0.0, y=0.0, z=0.0, r=0.0, source=GCS):
    return OperatorInput(axes=np.array([x, y, z, r]), source=source)


class Rig:
    """Drives a ModeMachine at 200 Hz with a simple vehicle: η follows the reference with lag τ.

    The vehicle is a first-order follower of the reference (η̇ = (η_d − η)/τ on held axes, rest on
    free axes) so released setpoints can be checked against where the vehicle really is.
    """

    def __init__(self, settings=None, failsafe=None, eta=None, tau=0.5):
        self.m = ModeMachine(settings or ModeSettings(stick_deadband=0.0), failsafe or FailsafeSettings())
        self.t = 0.0
        self.eta = np.zeros(6) if eta is None else np.array(eta, dtype=float)
        self.eta_dot = np.zeros(6)
        self.tau = tau
        self.health = 0
        self.mask = 0xFF
        self.overrun = 0
        self.hb = None
        self.leak = None  # the leak detector's wet_mask, read every leak_every ticks (None: no detector)
        self.leak_every = 40  # 5 Hz at 200 Hz

    def leak_readings(self):
        k = int(round(self.t / DT))
        if self.leak is None or k % self.leak_every:
            return ()
        return (LeakStatus(seq=k // self.leak_every + 1, t_sample=self.t, t_publish=self.t, wet_mask=self.leak),)

    def tick(self, inputs=(), requests=(), setpoint=None, move=True):
        d = self.m.update(TickInputs(t=self.t, eta=self.eta.copy(), estimate_health=self.health,
                                     eta_dot=self.eta_dot.copy(), operator_inputs=list(inputs),
                                     requests=list(requests), setpoint=setpoint, gcs_heartbeat_t=self.hb,
                                     thruster_healthy_mask=self.mask, overrun_streak=self.overrun,
                                     leak=self.leak_readings()))
        if move:
            if d.reference is not None:
                err = d.reference.eta - self.eta
                err[3:] = (err[3:] + math.pi) % (2 * math.pi) - math.pi
                self.eta_dot = np.where(d.held, err / self.tau, 0.0)
            else:
                self.eta_dot = np.zeros(6)
            self.eta = self.eta + self.eta_dot * DT
        self.t = round(self.t + DT, 9)
        return d

    def run(self, seconds, **kw):
        out = []
        for _ in range(int(round(seconds / DT))):
            out.append(self.tick(**kw))
        return out

    def armed_in(self, mode):
        self.tick(requests=[set_mode(mode)])
        d = self.tick(requests=[arm()])
        assert d.armed and d.mode == mode, d.events
        return d


# --- boot, arming, disarming ----------------------------------------------------------------
def test_boots_disarmed_with_zero_output():
    d = Rig().tick(inputs=[sticks(x=1.0)])
    assert not d.armed and d.mode == Mode.MANUAL and d.control == OFF
    assert np.all(d.wrench_body_open_loop == 0.0) and d.reference is None and not d.held.any()


def test_nothing_arms_by_accident():
    """Seeded random traffic without a valid arm request never arms the vehicle."""
    rng = np.random.default_rng(7)
    rig = Rig()
    modes = [int(m) for m in Mode] + [1, 5, 99]
    for k in range(3000):
        inputs = [sticks(*rng.uniform(-1, 1, 4), source=int(rng.choice([GCS, 42])))] if rng.random() < 0.5 else []
        reqs = []
        if rng.random() < 0.2:
            kind = int(rng.choice([0, OperatorRequest.DISARM, OperatorRequest.SET_MODE, 7]))
            reqs.append(OperatorRequest(seq=k, kind=kind, mode=int(rng.choice(modes)), source=GCS))
        if rng.random() < 0.05:  # arm requests, but from sources that are not allowed
            reqs.append(arm(source=int(rng.choice([0, 42, 254]))))
        rig.hb = rig.t if rng.random() < 0.1 else rig.hb
        rig.health = int(rng.choice([0, 0, 1, 2]))
        sp = Setpoint(eta=rng.uniform(-3, 3, 6)) if rng.random() < 0.05 else None
        d = rig.tick(inputs=inputs, requests=reqs, setpoint=sp)
        assert not d.armed and d.control == OFF and np.all(d.wrench_body_open_loop == 0.0)


@pytest.mark.parametrize("setup, reason", [
    (lambda r: setattr(r, "health", 1), "estimate unhealthy"),
    (lambda r: setattr(r, "health", 2), "estimate unhealthy"),
    (lambda r: r.tick(inputs=[sticks(x=0.5)]), "sticks not centred"),
    (lambda r: r.tick(requests=[set_mode(Mode.SURFACE)]), "arming not allowed in SURFACE"),
])
def test_arm_refused_with_reason(setup, reason):
    rig = Rig()
    setup(rig)
    d = rig.tick(requests=[arm()])
    assert not d.armed and d.control == OFF
    assert any(reason in e for e in d.events), d.events
    assert d.request_results == ((GCS, 1, reason),) or reason in d.request_results[0][2]


def test_non_finite_estimate_counts_as_unhealthy():
    rig = Rig()
    rig.eta[0] = math.nan
    d = rig.tick(requests=[arm()], move=False)
    assert not d.armed and d.request_results[0][2] == "estimate unhealthy"


def test_arm_refused_from_source_not_allowed():
    d = Rig().tick(requests=[arm(source=42)])
    assert not d.armed and "not allowed" in d.request_results[0][2]


def test_arm_accepted_from_gcs_and_from_vehicle_cli():
    for source in (GCS, 1):
        d = Rig().tick(requests=[arm(source=source)])
        assert d.armed and d.control == OPEN_LOOP and d.mode_changed
        assert d.request_results == ((source, 1, None),)


def test_disarm_gives_zero_thrust_on_the_next_tick():
    rig = Rig()
    rig.armed_in(Mode.MANUAL)
    d = rig.tick(inputs=[sticks(x=1.0, z=0.5)])
    assert d.control == OPEN_LOOP and d.wrench_body_open_loop[0] > 0
    d = rig.tick(requests=[disarm()])  # the request arrived since the previous tick
    assert not d.armed and d.control == OFF and np.all(d.wrench_body_open_loop == 0.0) and d.reference is None
    d = rig.tick(inputs=[sticks(x=1.0)])
    assert d.control == OFF and np.all(d.wrench_body_open_loop == 0.0)


def test_arm_then_stick_in_the_same_tick_arms_and_applies_the_stick():
    """MAVProxy's ``--cmd "arm throttle; rc 5 1700"`` lands in one poll: the arm was sent first."""
    rig = Rig()
    d = rig.tick(inputs=[sticks(x=0.5)], requests=[arm()])
    assert d.armed and d.wrench_body_open_loop[0] == pytest.approx(30.0)


def test_disarm_wins_over_arm_in_the_same_tick():
    rig = Rig()
    rig.armed_in(Mode.POSHOLD)
    d = rig.tick(requests=[arm(seq=8), disarm(seq=9)])
    assert not d.armed and d.control == OFF


# --- MANUAL, STABILIZE, ALT_HOLD ------------------------------------------------------------
def test_manual_maps_sticks_to_scaled_body_wrench():
    s = ModeSettings(stick_deadband=0.0, max_force_n=np.array([60.0, 50.0, 80.0]),
                     max_moment_nm=np.array([1.0, 2.0, 10.0]))
    rig = Rig(settings=s)
    rig.armed_in(Mode.MANUAL)
    d = rig.tick(inputs=[sticks(0.5, -1.0, 0.25, 1.0)])
    np.testing.assert_allclose(d.wrench_body_open_loop, [30.0, -50.0, 20.0, 0.0, 0.0, 10.0], atol=1e-12)
    assert d.control == OPEN_LOOP and d.reference is None and not d.held.any()


def test_stick_deadband_rescales():
    np.testing.assert_allclose(shape_sticks([0.04, 0.1, -1.0, 0.55], 0.1, 1.0), [0.0, 0.0, -1.0, 0.5], atol=1e-12)
    np.testing.assert_allclose(shape_sticks([2.0, -3.0, 0.0, 1.0], 0.0, 0.5), [0.5, -0.5, 0.0, 0.5])


def test_stabilize_levels_attitude_holds_heading_and_translates_open_loop():
    rig = Rig(eta=[1.0, 2.0, 3.0, 0.2, -0.1, 0.7])
    rig.tick(requests=[set_mode(Mode.STABILIZE)])
    d = rig.tick(requests=[arm()])
    assert d.control == CLOSED_LOOP and list(d.held) == [False, False, False, True, True, True]
    np.testing.assert_allclose(d.reference.eta[3:], [0.2, -0.1, 0.7], atol=0.5 * 1.0 * DT**2 + 1e-12)  # where it is
    ds = rig.run(8.0, inputs=[sticks(x=0.5, y=0.2, z=-0.5)])
    rolls = np.array([q.reference.eta[3] for q in ds])
    assert np.all(np.abs(np.diff(rolls)) <= 0.3 * DT + 1e-12)  # level_rate_rad_s
    assert abs(rolls[-1]) < 1e-3 and abs(ds[-1].reference.eta[4]) < 1e-3
    assert all(abs(q.reference.eta[5] - 0.7) < 1e-12 for q in ds)  # heading held
    np.testing.assert_allclose(ds[-1].wrench_body_open_loop, [30.0, 12.0, -40.0, 0, 0, 0], atol=1e-9)


def test_stabilize_yaw_stick_moves_heading_then_holds():
    rig = Rig()
    rig.armed_in(Mode.STABILIZE)
    ds = rig.run(1.0, inputs=[sticks(r=1.0)])
    assert ds[-1].reference.eta[5] > 0.2 and ds[-1].wrench_body_open_loop[5] == 0.0  # yaw by feedback
    rig.tick(inputs=[sticks()])
    hold = rig.run(3.0)
    psi = [q.reference.eta[5] for q in hold]
    assert np.all(np.diff(psi) >= -1e-12)  # never swings back
    assert abs(psi[-1] - psi[-200]) < 1e-12  # at rest


def test_alt_hold_holds_depth_and_z_stick_moves_it():
    rig = Rig(eta=[0, 0, 2.0, 0, 0, 0])
    rig.armed_in(Mode.ALT_HOLD)
    assert list(rig.m.last.held) == [False, False, True, True, True, True]
    ds = rig.run(2.0, inputs=[sticks(x=1.0)])
    assert all(abs(q.reference.eta[2] - 2.0) < 1e-12 for q in ds)
    assert ds[-1].wrench_body_open_loop[0] == pytest.approx(60.0) and ds[-1].wrench_body_open_loop[2] == 0.0
    ds = rig.run(2.0, inputs=[sticks(z=-1.0)])  # throttle up → shallower
    zs = np.array([q.reference.eta[2] for q in ds])
    assert zs[-1] < 2.0 - 0.2 and np.all(np.diff(zs) <= 1e-12)
    assert np.all(np.abs([q.reference.eta_dot[2] for q in ds]) <= 0.2 + 1e-12)


# --- POSHOLD --------------------------------------------------------------------------------
def test_poshold_stick_moves_setpoint_smoothly_in_body_heading():
    rig = Rig(eta=[0, 0, 1.0, 0, 0, math.pi / 2])  # facing east: forward stick moves +y
    rig.armed_in(Mode.POSHOLD)
    ds = rig.run(2.0, inputs=[sticks(x=1.0)])
    v = np.array([q.reference.eta_dot[:2] for q in ds])
    assert np.all(np.abs(np.diff(v, axis=0)) <= 0.5 * DT + 1e-12)  # accel_xy_m_s2
    assert np.all(np.hypot(v[:, 0], v[:, 1]) <= 0.3 + 1e-12)  # speed_xy_m_s
    assert v[-1, 1] == pytest.approx(0.3) and abs(v[-1, 0]) < 1e-12
    assert ds[-1].reference.eta[1] > 0.3 and abs(ds[-1].reference.eta[0]) < 1e-9


def test_poshold_release_setpoint_stays_no_bounce_back():
    s = ModeSettings(stick_deadband=0.0)
    rig = Rig(settings=s, eta=[0, 0, 1.0, 0, 0, 0])
    rig.armed_in(Mode.POSHOLD)
    start = rig.eta.copy()
    moving = rig.run(4.0, inputs=[sticks(x=1.0)])
    lead = moving[-1].reference.eta[0] - rig.eta[0]
    assert lead > 0.1  # the lagging vehicle trails the moving setpoint
    release_eta, release_v = rig.eta.copy(), rig.eta_dot[0]
    after = rig.run(6.0, inputs=[sticks()])
    xs = np.array([q.reference.eta[0] for q in after])
    a, j = s.brake_xy_m_s2, s.jerk_xy_m_s3
    assert release_v >= a**2 / j  # long enough to reach the brake deceleration
    stop = release_v * (release_v / a + a / j) / 2  # the deceleration ramps in and out over a/j
    assert xs[0] >= release_eta[0] - 1e-12  # captured at the vehicle, not at the leading setpoint
    assert np.all(np.diff(xs) >= -1e-12)  # never moves back toward the start
    assert xs[-1] - release_eta[0] == pytest.approx(stop, abs=1e-3)
    assert xs[-1] - start[0] > 0.5  # not bounced back to where the move began
    assert abs(xs[-1] - xs[-int(5.0 / DT)]) < 1e-12  # 5 s later the setpoint is where it stopped
    assert abs(rig.eta[0] - release_eta[0]) < 0.05  # and the follower is within 5 cm of the release point
    acc = np.array([q.reference.eta_ddot[0] for q in moving + after])
    assert np.max(np.abs(acc)) <= s.brake_xy_m_s2 + 1e-9  # no feed-forward spike at the capture
    assert np.max(np.abs(np.diff(acc))) <= 2 * j * DT  # nor a step: a/j per tick ramps it (a step was 10 j·DT)


def test_poshold_without_capture_would_bounce_the_lead():
    """Control case: with capture off the release point is the leading setpoint, not the vehicle."""
    s = ModeSettings(stick_deadband=0.0, capture_on_release=False)
    rig = Rig(settings=s)
    rig.armed_in(Mode.POSHOLD)
    rig.run(4.0, inputs=[sticks(x=1.0)])
    release = rig.eta[0]
    rig.run(6.0, inputs=[sticks()])
    assert rig.eta[0] - release > 0.1


def test_poshold_leash_bounds_setpoint_when_vehicle_is_stuck():
    rig = Rig()
    rig.armed_in(Mode.POSHOLD)
    for _ in range(int(3.0 / DT)):
        d = rig.tick(inputs=[sticks(x=1.0, z=1.0, r=1.0)], move=False)
    lead = d.reference.eta - rig.eta
    assert lead[0] == pytest.approx(0.3) and lead[2] == pytest.approx(0.3) and lead[5] == pytest.approx(0.5)


def test_poshold_holds_against_a_push_without_following_it():
    rig = Rig()
    rig.armed_in(Mode.POSHOLD)
    rig.eta[0] = 0.4  # the vehicle is pushed away; sticks centred
    ds = rig.run(0.5, move=False)
    assert all(abs(q.reference.eta[0]) < 1e-12 for q in ds)


# --- bumpless switches ----------------------------------------------------------------------
def test_switch_into_hold_starts_at_the_estimate_with_its_rate():
    rig = Rig(eta=[1.0, -1.0, 2.0, 0.05, 0.0, 0.3])
    rig.armed_in(Mode.MANUAL)
    rig.eta_dot = np.array([0.2, 0.0, -0.1, 0.0, 0.0, 0.1])
    d = rig.tick(requests=[set_mode(Mode.POSHOLD)], move=False)
    assert d.mode_changed and d.blend == 0.0 and d.mode == Mode.POSHOLD
    # the setpoint starts at the estimate with the estimate's rate, then brakes (sticks centred)
    s = rig.m.settings
    # the acceleration starts at zero and changes by one jerk step (or the whole brake if that is less)
    dv = np.minimum([s.brake_xy_m_s2, s.brake_z_m_s2, s.brake_yaw_rad_s2],
                    np.array([s.jerk_xy_m_s3, s.jerk_z_m_s3, s.jerk_yaw_rad_s3]) * DT) * DT
    v1 = np.array([0.2, -0.1, 0.1]) - np.sign([0.2, -0.1, 0.1]) * dv
    np.testing.assert_allclose(d.reference.eta_dot[[0, 2, 5]], v1, atol=1e-12)
    v0 = np.array([0.2, -0.1, 0.1])
    np.testing.assert_allclose(d.reference.eta[[0, 2, 5]], rig.eta[[0, 2, 5]] + 0.5 * (v0 + v1) * DT, atol=1e-12)
    assert abs(d.reference.eta[3] - 0.05) <= 0.5 * s.level_accel_rad_s2 * DT**2 + 1e-12
    blends = [rig.tick().blend for _ in range(int(0.6 / DT))]
    assert blends[0] > 0 and blends[-1] == 1.0 and np.all(np.diff(blends) >= 0)


def test_switch_between_hold_modes_keeps_the_reference_continuous():
    rig = Rig()
    rig.armed_in(Mode.POSHOLD)
    rig.run(1.0, inputs=[sticks(x=1.0, z=1.0)])
    before = rig.tick(inputs=[sticks(x=1.0, z=1.0)])
    after = rig.tick(inputs=[sticks(x=1.0, z=1.0)], requests=[set_mode(Mode.ALT_HOLD)])
    assert after.mode == Mode.ALT_HOLD
    # depth, roll, pitch, heading held in both: they continue (one tick of motion, no jump)
    assert abs(after.reference.eta[2] - before.reference.eta[2]) <= 0.2 * DT + 1e-9
    assert not after.held[0] and after.wrench_body_open_loop[0] == pytest.approx(60.0)


# --- GUIDED, AUTO, SURFACE ------------------------------------------------------------------
def test_guided_shapes_the_external_setpoint():
    rig = Rig(eta=[0, 0, 1.0, 0, 0, 0], tau=0.3)
    rig.armed_in(Mode.GUIDED)
    target = np.array([2.0, -1.0, 1.5, 0.0, 0.0, 1.0])
    ds = [rig.tick(setpoint=Setpoint(eta=target))] + rig.run(20.0)
    assert all(q.reference_source == "setpoint" for q in ds)
    v = np.array([q.reference.eta_dot for q in ds])
    assert np.all(np.abs(v[:, :2]) <= 0.3 + 1e-9) and np.all(np.abs(np.diff(v[:, 0])) <= 0.5 * DT + 1e-9)
    np.testing.assert_allclose(ds[-1].reference.eta, target, atol=1e-3)


def test_guided_before_any_setpoint_holds_entry_pose():
    rig = Rig(eta=[1.0, 1.0, 1.0, 0, 0, 0.5])
    rig.armed_in(Mode.GUIDED)
    ds = rig.run(1.0)
    np.testing.assert_allclose(ds[-1].reference.eta, [1.0, 1.0, 1.0, 0, 0, 0.5], atol=1e-9)


def test_auto_hands_the_trajectory_to_the_core_with_entry_time_and_pose():
    rig = Rig(eta=[0.5, 0, 1.0, 0, 0, 0])
    rig.armed_in(Mode.MANUAL)
    t_switch = rig.t
    d = rig.tick(requests=[set_mode(Mode.AUTO)])
    assert d.control == CLOSED_LOOP and d.reference_source == "trajectory" and d.reference is None
    assert d.mode_t0 == t_switch and d.mode_entry_eta[0] == 0.5 and d.held.all()


def test_stick_override_hands_auto_to_poshold():
    rig = Rig()
    rig.armed_in(Mode.AUTO)
    d = rig.tick(inputs=[sticks(x=0.1)])
    assert d.mode == Mode.AUTO  # below the threshold
    d = rig.tick(inputs=[sticks(x=0.6)])
    assert d.mode == Mode.POSHOLD and any("stick override" in e for e in d.events)


def test_surface_ascends_at_the_configured_rate_and_holds_position():
    rig = Rig(eta=[1.0, 2.0, 2.0, 0, 0, 0.3], tau=0.2)
    rig.armed_in(Mode.POSHOLD)
    rig.tick(requests=[set_mode(Mode.SURFACE)])
    ds = rig.run(20.0)
    z = np.array([q.reference.eta[2] for q in ds])
    assert np.all(np.diff(z) <= 1e-12) and np.all(-np.diff(z) <= 0.2 * DT + 1e-9)
    assert abs(z[-1]) < 2e-3
    assert any("surfaced" in e for q in ds for e in q.events)
    np.testing.assert_allclose(ds[-1].reference.eta[[0, 1, 5]], [1.0, 2.0, 0.3], atol=1e-9)


# --- failsafes ------------------------------------------------------------------------------
def _first(ds, pred):
    return next((q for q in ds if pred(q)), None)


def test_gcs_failsafe_fires_within_timeout_plus_one_tick():
    rig = Rig()
    rig.hb = 0.0
    rig.armed_in(Mode.MANUAL)
    for k in range(10):  # heartbeats at 1 Hz until t = 9 s
        rig.hb = float(k)
        rig.run(1.0)
    ds = rig.run(7.0)
    fired = _first(ds, lambda q: q.failsafe_bits & Failsafe.GCS)
    assert fired is not None and 14.0 < fired.t <= 14.0 + DT + 1e-9  # last heartbeat 9 s + 5 s
    assert fired.mode == Mode.POSHOLD and fired.armed  # default action
    assert any("failsafe gcs" in e for e in fired.events)
    rig.hb = rig.t
    d = rig.tick()
    assert not d.failsafe_bits & Failsafe.GCS and any("gcs cleared" in e for e in d.events)


def test_gcs_failsafe_silent_until_a_gcs_was_seen():
    rig = Rig()
    rig.armed_in(Mode.MANUAL)
    ds = rig.run(8.0)
    assert all(q.failsafe_bits == 0 or q.failsafe_bits == Failsafe.PILOT_INPUT for q in ds)
    assert not any(q.failsafe_bits & Failsafe.GCS for q in ds)


@pytest.mark.parametrize("action, check", [
    (Action.DISARM, lambda d: not d.armed and d.control == OFF),
    (Action.SURFACE, lambda d: d.mode == Mode.SURFACE),
    (Action.ALT_HOLD, lambda d: d.mode == Mode.ALT_HOLD),
    (Action.WARN, lambda d: d.mode == Mode.MANUAL and d.armed),
])
def test_gcs_failsafe_actions(action, check):
    rig = Rig(failsafe=FailsafeSettings(gcs=FailsafeRule(2.0, action)))
    rig.hb = 0.0
    rig.armed_in(Mode.MANUAL)
    rig.run(2.0, inputs=[sticks()])
    d = rig.tick(inputs=[sticks()])
    assert d.failsafe_bits & Failsafe.GCS and check(d), d.events


def test_gcs_failsafe_to_a_hold_mode_with_bad_estimate_disarms():
    rig = Rig(failsafe=FailsafeSettings(gcs=FailsafeRule(1.0, Action.POSHOLD),
                                        estimator=FailsafeRule(60.0, Action.MANUAL)))
    rig.hb = 0.0
    rig.armed_in(Mode.MANUAL)
    rig.health = 2
    ds = rig.run(1.1, inputs=[sticks()])
    assert not ds[-1].armed and any("needs an estimate (it is bad)" in e for q in ds for e in q.events)


def test_pilot_input_failsafe_neutralises_sticks_in_manual():
    rig = Rig()
    rig.armed_in(Mode.MANUAL)
    rig.tick(inputs=[sticks(x=1.0, r=-0.5)])
    t_last = rig.t - DT
    ds = rig.run(4.0)  # the pilot goes silent; the last stick would otherwise persist
    held_on = [q for q in ds if q.t - t_last <= 3.0]
    assert all(q.wrench_body_open_loop[0] == pytest.approx(60.0) for q in held_on)
    fired = _first(ds, lambda q: q.failsafe_bits & Failsafe.PILOT_INPUT)
    assert fired is not None and 3.0 < fired.t - t_last <= 3.0 + DT + 1e-9
    assert np.all(fired.wrench_body_open_loop == 0.0) and fired.armed and fired.mode == Mode.MANUAL
    d = rig.tick(inputs=[sticks(y=0.5)])  # the pilot is back
    assert not d.failsafe_bits & Failsafe.PILOT_INPUT and d.wrench_body_open_loop[1] == pytest.approx(30.0)


def test_pilot_input_failsafe_not_in_auto_and_disarm_action():
    rig = Rig()
    rig.armed_in(Mode.AUTO)
    assert not any(q.failsafe_bits & Failsafe.PILOT_INPUT for q in rig.run(4.0))
    rig = Rig(failsafe=FailsafeSettings(pilot_input=FailsafeRule(1.0, Action.DISARM)))
    rig.armed_in(Mode.POSHOLD)
    ds = rig.run(1.1)
    assert not ds[-1].armed


def test_estimator_failsafe_rides_through_a_glitch_then_falls_back_to_manual():
    rig = Rig()
    rig.armed_in(Mode.POSHOLD)
    rig.health = 1
    ds = rig.run(0.4)
    rig.health = 0
    ds += rig.run(0.2)
    assert all(q.mode == Mode.POSHOLD and not q.failsafe_bits & Failsafe.ESTIMATOR for q in ds)
    rig.health = 2
    t_bad = rig.t
    ds = rig.run(0.6)
    fired = _first(ds, lambda q: q.failsafe_bits & Failsafe.ESTIMATOR)
    assert fired is not None and 0.5 <= fired.t - t_bad <= 0.5 + DT + 1e-9
    assert fired.mode == Mode.MANUAL and fired.control == OPEN_LOOP and fired.armed
    d = rig.tick(requests=[set_mode(Mode.POSHOLD)])
    assert d.mode == Mode.MANUAL and "needs an estimate (it is bad)" in d.request_results[0][2]


def test_degraded_estimate_is_flown_on_without_a_failsafe():
    """A degraded estimate (a sensor late, the filter coasting) lasts longer than the failsafe's
    timeout: no failsafe, the hold mode stays, and POSHOLD may still be entered; arming waits for ok."""
    rig = Rig()
    rig.armed_in(Mode.MANUAL)
    rig.health = 1
    d = rig.tick(requests=[set_mode(Mode.POSHOLD)])
    assert d.request_results[0][2] is None and d.mode == Mode.POSHOLD
    ds = rig.run(2.0)
    assert all(q.mode == Mode.POSHOLD and q.armed and not q.failsafe_bits for q in ds)
    rig = Rig()
    rig.health = 1
    assert rig.tick(requests=[arm()]).request_results[0][2] == "estimate unhealthy"


def test_thruster_failsafe_after_timeout():
    rig = Rig(failsafe=FailsafeSettings(thruster=FailsafeRule(0.5, Action.SURFACE)))
    rig.armed_in(Mode.POSHOLD)
    rig.mask = 0xFF & ~(1 << 3)
    t_bad = rig.t
    ds = rig.run(0.6)
    fired = _first(ds, lambda q: q.failsafe_bits & Failsafe.THRUSTER)
    assert fired is not None and 0.5 <= fired.t - t_bad <= 0.5 + DT + 1e-9 and fired.mode == Mode.SURFACE
    rig = Rig()  # default: warn only (the allocator already reallocates)
    rig.armed_in(Mode.POSHOLD)
    rig.mask = 0x7F
    ds = rig.run(1.0)
    assert ds[-1].failsafe_bits & Failsafe.THRUSTER and ds[-1].mode == Mode.POSHOLD and ds[-1].armed


def test_overrun_streak_failsafe_disarms():
    rig = Rig(failsafe=FailsafeSettings(overrun=OverrunRule(20, Action.DISARM)))
    rig.armed_in(Mode.MANUAL)
    rig.overrun = 19
    assert rig.tick(inputs=[sticks()]).armed
    rig.overrun = 20
    d = rig.tick(inputs=[sticks()])
    assert not d.armed and d.control == OFF and d.failsafe_bits & Failsafe.OVERRUN


def leak_rig(action, mode=Mode.POSHOLD, eta=(1.0, 2.0, 3.0, 0.0, 0.0, 0.3)):
    rig = Rig(failsafe=FailsafeSettings(leak=LeakRule(action)), eta=eta, tau=0.2)
    rig.leak = 0  # a detector that reports dry
    rig.armed_in(mode)
    ds = rig.run(1.0, inputs=[sticks()])
    assert all(not q.failsafe_bits for q in ds) and ds[-1].mode == mode
    return rig


def test_leak_surface_enters_surface_at_the_next_reading_and_stays_armed():
    """FS_LEAK_ENABLE = 2: SURFACE on the first wet reading, still armed (ArduSub), the ascent shaped."""
    rig = leak_rig(Action.SURFACE)
    t_wet = rig.t
    rig.leak = 0b1
    ds = rig.run(3.0, inputs=[sticks()])
    fired = _first(ds, lambda q: q.failsafe_bits & Failsafe.LEAK)
    assert fired is not None and fired.t - t_wet <= rig.leak_every * DT + 1e-9  # within one detector period
    assert fired.mode == Mode.SURFACE and fired.armed and fired.mode_changed
    assert "failsafe leak: surface (probe 0 wet)" in fired.events
    after = [q for q in ds if q.t >= fired.t]
    assert all(q.armed and q.mode == Mode.SURFACE and q.control == CLOSED_LOOP for q in after)
    z = np.array([q.reference.eta[2] for q in after])
    assert np.all(np.diff(z) <= 1e-12) and z[0] - z[-1] > 0.3  # ascending toward surface_z_m
    np.testing.assert_allclose(after[-1].reference.eta[[0, 1, 5]], [1.0, 2.0, 0.3], atol=1e-9)


def test_leak_warn_only_keeps_the_mode_and_reports_the_event():
    rig = leak_rig(Action.WARN)
    rig.leak = 0b101
    ds = rig.run(1.0, inputs=[sticks()])
    fired = _first(ds, lambda q: q.failsafe_bits & Failsafe.LEAK)
    assert fired is not None and fired.events == ("failsafe leak: warn (probes 0,2 wet)",)
    assert all(q.mode == Mode.POSHOLD and q.armed for q in ds)
    assert sum("failsafe leak" in e for q in ds for e in q.events) == 1  # once, on the rising edge
    d = rig.tick(requests=[disarm()])
    d = rig.tick(requests=[arm()])
    assert d.armed and d.failsafe_bits & Failsafe.LEAK  # warn only does not block arming


def test_leak_disabled_does_nothing():
    rig = leak_rig(Action.NONE)
    rig.leak = 0xFF
    ds = rig.run(2.0, inputs=[sticks()])
    assert all(q.failsafe_bits == 0 and q.mode == Mode.POSHOLD and q.armed and not q.events for q in ds)


def test_leak_latches_when_the_probe_dries_and_blocks_arming():
    rig = leak_rig(Action.SURFACE)
    rig.leak = 0b1
    rig.run(0.5, inputs=[sticks()])
    rig.leak = 0  # the probe dries (water sloshed away from it): the hull is still wet
    ds = rig.run(2.0, inputs=[sticks()])
    assert all(q.failsafe_bits & Failsafe.LEAK and q.mode == Mode.SURFACE and q.armed for q in ds)
    assert not any("cleared" in e for q in ds for e in q.events)
    d = rig.tick(requests=[set_mode(Mode.MANUAL)], inputs=[sticks()])  # the pilot may still drive it home
    assert d.mode == Mode.MANUAL and d.armed
    rig.tick(requests=[disarm()])
    d = rig.tick(requests=[arm()])
    assert not d.armed and d.request_results[0][2] == "failsafe active: leak"
    assert rig.tick().control == OFF


def test_leak_latch_is_released_only_by_disabling_the_failsafe():
    rig = leak_rig(Action.SURFACE)
    rig.leak = 0b1
    rig.run(0.5, inputs=[sticks()])
    rig.tick(requests=[disarm()])
    table = {p.name: p for p in mode_parameters(rig.m)}
    table["FS_LEAK_ENABLE"].apply(0.0)  # the operator's deliberate act
    d = rig.tick()
    assert not d.failsafe_bits and "failsafe leak cleared" in d.events
    rig.tick(requests=[set_mode(Mode.MANUAL)])
    assert rig.tick(requests=[arm()]).armed
    table["FS_LEAK_ENABLE"].apply(1.0)  # enabled again: the water is still there
    d = rig.tick()
    assert d.failsafe_bits & Failsafe.LEAK and d.events == ("failsafe leak: warn (probe 0 wet)",)


def test_a_silent_or_absent_leak_detector_is_not_a_leak():
    rig = leak_rig(Action.SURFACE)
    rig.leak = None  # the detector stops publishing
    ds = rig.run(5.0, inputs=[sticks()])
    assert all(not q.failsafe_bits and q.mode == Mode.POSHOLD for q in ds)
    rig = Rig()  # a vehicle without a detector arms and flies
    rig.armed_in(Mode.POSHOLD)
    assert not any(q.failsafe_bits for q in rig.run(2.0, inputs=[sticks()]))


def test_leak_while_disarmed_never_arms_and_keeps_zero_output():
    rig = Rig(failsafe=FailsafeSettings(leak=LeakRule(Action.SURFACE)))
    rig.leak = 0b1
    ds = rig.run(1.0)
    fired = _first(ds, lambda q: q.failsafe_bits & Failsafe.LEAK)
    assert fired is not None and "failsafe leak: surface (probe 0 wet)" in fired.events
    assert all(not q.armed and q.control == OFF and np.all(q.wrench_body_open_loop == 0) for q in ds)
    assert ds[-1].mode == Mode.MANUAL  # the action runs only while armed


def test_leak_surface_is_kept_against_a_later_hold_mode_failsafe():
    rig = leak_rig(Action.SURFACE)
    rig.m.failsafe = replace(rig.m.failsafe, gcs=FailsafeRule(1.0, Action.POSHOLD))
    rig.hb = rig.t
    rig.leak = 0b1
    rig.run(0.5, inputs=[sticks()])
    ds = rig.run(1.5, inputs=[sticks()])  # the GCS goes silent during the ascent
    fired = _first(ds, lambda q: q.failsafe_bits & Failsafe.GCS)
    assert fired is not None and "failsafe gcs: SURFACE kept (leak)" in fired.events
    assert all(q.mode == Mode.SURFACE and q.armed for q in ds)


def test_leak_surface_with_a_bad_estimate_disarms():
    rig = leak_rig(Action.SURFACE)
    rig.health = 2  # bad, before the estimator failsafe's timeout: SURFACE cannot be flown
    rig.leak = 0b1
    ds = rig.run(0.3, inputs=[sticks()])
    fired = _first(ds, lambda q: q.failsafe_bits & Failsafe.LEAK)
    assert fired is not None and not fired.armed and fired.control == OFF
    assert any("failsafe leak: SURFACE needs an estimate" in e for e in fired.events)


def test_leak_settings_and_parameter_use_ardusub_codes():
    with pytest.raises(ConfigError, match="leak.action 'poshold'"):
        FailsafeSettings(leak=LeakRule(Action.POSHOLD))
    m = ModeMachine()
    assert m.failsafe.leak.action == Action.SURFACE
    p = {q.name: q for q in mode_parameters(m)}["FS_LEAK_ENABLE"]
    assert (p.value, p.min, p.max) == (2.0, 0.0, 2.0)
    for code, action in ((0, Action.NONE), (1, Action.WARN), (2, Action.SURFACE)):
        p.apply(float(code))
        assert m.failsafe.leak.action == action
    with pytest.raises(ValueError, match="FS_LEAK_ENABLE must be 0, 1 or 2"):
        p.apply(1.5)
    assert m.failsafe.leak.action == Action.SURFACE


def test_arming_refused_while_a_blocking_failsafe_is_active():
    rig = Rig(failsafe=FailsafeSettings(thruster=FailsafeRule(0.0, Action.DISARM)))
    rig.mask = 0x0F
    rig.tick()
    d = rig.tick(requests=[arm()])
    assert not d.armed and "failsafe active: thruster" in d.request_results[0][2]


def test_failsafe_settings_reject_actions_that_cannot_help():
    with pytest.raises(ConfigError, match="estimator.action 'poshold'"):
        FailsafeSettings(estimator=FailsafeRule(0.5, Action.POSHOLD))
    with pytest.raises(ConfigError, match="pilot_input.action 'surface'"):
        FailsafeSettings(pilot_input=FailsafeRule(3.0, Action.SURFACE))


# --- parameters and config ------------------------------------------------------------------
def test_parameters_change_the_machine_live_and_validate():
    m = ModeMachine()
    table = {p.name: p for p in mode_parameters(m)}
    assert table["FS_GCS_TIMEOUT"].value == 5.0 and table["FS_PILOT_TIMEOUT"].value == 3.0
    table["FS_GCS_TIMEOUT"].apply(2.5)
    assert m.failsafe.gcs.timeout_s == 2.5
    table["FS_GCS_ENABLE"].apply(float(Action.DISARM))
    assert m.failsafe.gcs.action == Action.DISARM
    with pytest.raises(ValueError, match="estimator.action 'poshold'"):
        table["FS_EKF_ACTION"].apply(float(Action.POSHOLD))
    with pytest.raises(ValueError, match="integer"):
        table["FS_OVR_STREAK"].apply(2.5)
    table["PILOT_SPEED_XY"].apply(0.1)
    assert m.settings.speed_xy_m_s == 0.1
    assert table["PILOT_ACCEL_Z"].value == 100.0 * ModeSettings().accel_z_m_s2  # ArduSub's cm/s²
    table["PILOT_ACCEL_Z"].apply(250.0)
    assert m.settings.accel_z_m_s2 == pytest.approx(2.5, rel=1e-15)
    assert all(p.integer == p.name.startswith(("FS_GCS_ENABLE", "FS_PILOT_INPUT", "FS_EKF_ACTION", "FS_ESC_ACTION",
                                               "FS_OVR_ACTION", "FS_OVR_STREAK", "FS_LEAK_ENABLE"))
               for p in mode_parameters(m))


def test_default_config_loads_with_ardusub_timeouts():
    cfg = load_operator_config("default")
    assert cfg.failsafe.gcs.timeout_s == 5.0 and cfg.failsafe.pilot_input.timeout_s == 3.0
    assert cfg.failsafe.leak.action == Action.SURFACE
    assert cfg.modes.initial_mode == Mode.MANUAL and cfg.modes.allowed_sources == frozenset({1, 245, 255})


@pytest.mark.parametrize("text, match", [
    ('[failsafe.gcs]\naction = "explode"\n', "failsafe.gcs.action: 'explode'"),
    ('[failsafe.gcs]\ntimeout = 5.0\n', "unknown key"),
    ('[modes]\nspeed_xy_m_s = -1.0\n', "speed_xy_m_s"),
    ('[modes]\ninitial_mode = "ACRO"\n', "initial_mode"),
    ('[failsafe.estimator]\naction = "poshold"\n', "estimator.action"),
    ('[failsafe.leak]\naction = "disarm"\n', "leak.action 'disarm' is not one of none, surface, warn"),
    ('[failsafe.leak]\ntimeout_s = 1.0\n', "unknown key 'timeout_s'"),
])
def test_bad_config_is_refused_naming_the_field(tmp_path, text, match):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=match):
        load_operator_config(p)


def test_settings_replace_keeps_validation():
    with pytest.raises(ConfigError, match="stick_deadband"):
        replace(ModeSettings(), stick_deadband=1.5)


# --- the setpoint's jerk limit ---------------------------------------------------------------
def test_rate_limited_step_without_a_jerk_limit_is_the_acceleration_limited_step():
    from rov_hil.supervisor import rate_limited_step

    rng = np.random.default_rng(3)
    for _ in range(200):
        p, v, a, vc = (rng.normal(size=6) for _ in range(4))
        a_max = rng.uniform(0.1, 3.0, 6)
        p1, v1, a1 = rate_limited_step(p, v, a, vc, a_max, np.full(6, np.inf), DT)
        np.testing.assert_allclose(v1, v + np.clip(vc - v, -a_max * DT, a_max * DT), atol=1e-15)
        np.testing.assert_allclose(p1, p + 0.5 * (v + v1) * DT, atol=1e-15)
        np.testing.assert_allclose(a1, (v1 - v) / DT, atol=1e-12)


@pytest.mark.parametrize("v_cmd", [0.3, -0.05, 0.001])
def test_jerk_limited_step_reaches_the_velocity_without_overshoot_or_steps(v_cmd):
    from rov_hil.supervisor import rate_limited_step

    a_max, j = np.array([2.0]), np.array([40.0])
    p, v, a = np.zeros(1), np.zeros(1), np.zeros(1)
    vs, accs = [], [0.0]
    for _ in range(int(1.0 / DT)):
        p, v, a = rate_limited_step(p, v, a, np.array([v_cmd]), a_max, j, DT)
        vs.append(v[0])
        accs.append(a[0])
    vs, accs = np.array(vs), np.array(accs)
    assert vs[-1] == pytest.approx(v_cmd, abs=1e-12) and accs[-1] == pytest.approx(0.0, abs=1e-9)
    assert np.all(np.abs(vs) <= abs(v_cmd) + 1e-12) and np.all(vs * np.sign(v_cmd) >= -1e-12)  # no overshoot
    assert np.all(np.abs(accs) <= a_max[0] + 1e-12)
    assert np.max(np.abs(np.diff(accs))) <= 1.25 * j[0] * DT  # one jerk step a tick (the landing a little more)
