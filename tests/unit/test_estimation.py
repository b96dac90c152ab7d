"""Estimator: process and measurement models, fusion, consistency, health, degradation."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from firmware_sim.sensors import SensorSuite
from rov_hil.config import load_vehicle
from rov_hil.contract.messages import ArmJoints, DepthSample, Estimate, ImuSample, SimTruth, decode
from rov_hil.errors import ConfigError
from rov_hil.estimation import (
    FLAG_ARM_STALE,
    FLAG_DEPTH_STALE,
    FLAG_IMU_STALE,
    HEALTH_BAD,
    HEALTH_OK,
    HEALTH_DEGRADED,
    make_estimator,
)
from rov_hil.estimation.filter import ImuBuffer
from rov_hil.estimation.measurements import DepthModel, pose_residual
from rov_hil.estimation.process import (
    ProcessNoise,
    discrete_transition,
    integrate,
    process_jacobians,
    process_noise,
    state_derivative,
)
from rov_hil.estimation.specs import DepthSpec
from rov_hil.estimation.validation import anees_band, body_motion, circle_with_wobble, nees, state_error
from rov_hil.kinematics import wrap, wrap_angle


@pytest.fixture(scope="module")
def cfg():
    return load_vehicle()


def with_raw(cfg, section: str, **values):
    raw = {k: (dict(v) if isinstance(v, dict) else v) for k, v in cfg.raw.items()}
    raw.setdefault(section, {}).update(values)
    return replace(cfg, raw=raw)


def simulate(cfg, kind="ekf", seed=0, duration=4.0, dt=0.005, t0=0.0, faults=None, reset=True, eta_offset=None,
             inject=None):
    """Open-loop kinematic truth (the circle with wobble) → sensors → estimator, once per dt."""
    suite = SensorSuite(cfg, seed=seed)
    if faults is not None:
        faults(suite)
    est = make_estimator(cfg, kind)
    e0, ed0, edd0 = circle_with_wobble(t0)
    nu0, _ = body_motion(e0, ed0, edd0)
    if reset:
        est.reset(e0 if eta_offset is None else e0 + eta_offset, nu0, t0)
    rows = []
    for k in range(int(round(duration / dt)) + 1):
        t = t0 + k * dt
        eta, eta_d, eta_dd = circle_with_wobble(t)
        nu, nu_dot = body_motion(eta, eta_d, eta_dd)
        ms = suite.sample(t, eta, nu, nu_dot)
        arm, imu = inject(t) if inject is not None else ([], [])
        st = est.step(t, arm + [m for m in ms if isinstance(m, ArmJoints)],
                      imu + [m for m in ms if isinstance(m, ImuSample)],
                      [m for m in ms if isinstance(m, DepthSample)])
        rows.append((t, eta, nu, st))
    return est, suite, rows


def errors(rows, t_from):
    e = [np.concatenate([state_error(eta, st.eta), nu - st.nu]) for t, eta, nu, st in rows if t >= t_from]
    return np.array(e)


# --- process model --------------------------------------------------------------------------
def _xdot(x, gyro, accel, g):
    om = [gyro[i] - x[9 + i] for i in range(3)]
    f = [accel[i] - x[12 + i] for i in range(3)]
    return np.concatenate([state_derivative(list(x), om, f, g), np.zeros(6)])


def test_process_jacobians_match_finite_differences():
    rng = np.random.default_rng(0)
    h = 1e-6
    for _ in range(5):
        x = np.concatenate([rng.normal(size=3), rng.uniform(-0.4, 0.4, 2), rng.uniform(-4, 4, 1),
                            rng.normal(size=3) * 0.5, rng.normal(size=6) * 0.01])
        gyro, accel = rng.normal(size=3) * 0.3, rng.normal(size=3) + [0, 0, -9.81]
        A, G = process_jacobians(x, gyro, accel, 9.81)
        for j in range(15):
            d = np.zeros(15)
            d[j] = h
            fd = (_xdot(x + d, gyro, accel, 9.81) - _xdot(x - d, gyro, accel, 9.81)) / (2 * h)
            np.testing.assert_allclose(A[:, j], fd, atol=1e-8)
        # the white noises enter like the negated inputs:
        # ∂ẋ/∂n_g = −∂ẋ/∂ω_m, ∂ẋ/∂n_a = −∂ẋ/∂f_m
        for j in range(3):
            d = np.zeros(3)
            d[j] = h
            dg = (_xdot(x, gyro + d, accel, 9.81) - _xdot(x, gyro - d, accel, 9.81)) / (2 * h)
            da = (_xdot(x, gyro, accel + d, 9.81) - _xdot(x, gyro, accel - d, 9.81)) / (2 * h)
            np.testing.assert_allclose(G[:, j], -dg, atol=1e-8)
            np.testing.assert_allclose(G[:, 3 + j], -da, atol=1e-8)
        np.testing.assert_array_equal(G[9:, 6:], np.eye(6))


def test_discretisation_agrees_with_the_dense_route():
    """F = I + AΔt and Q = G Q_c Gᵀ Δt, filled from structural non-zeros, equal the dense products."""
    rng = np.random.default_rng(7)
    noise = ProcessNoise(1.7e-4, 5.9e-4, 2e-5, 1e-4)
    for _ in range(5):
        x = np.concatenate([rng.normal(size=3), rng.uniform(-0.4, 0.4, 2), rng.uniform(-4, 4, 1),
                            rng.normal(size=3), rng.normal(size=6) * 0.01])
        gyro, accel = rng.normal(size=3) * 0.3, rng.normal(size=3)
        A, G = process_jacobians(x, gyro, accel, 9.81)
        F, Q = discrete_transition(x, gyro, accel, 0.01, 9.81, noise)
        np.testing.assert_allclose(F, np.eye(15) + 0.01 * A, rtol=0, atol=1e-15)
        dense = (G * (noise.diagonal * 0.01)) @ G.T
        np.testing.assert_allclose(Q, dense, rtol=1e-12, atol=1e-24)
        np.testing.assert_array_equal(process_noise(x, gyro, 0.01, noise), Q)


def test_integration_follows_a_steady_turn():
    # level, u = 0.5 m/s, r = 0.2 rad/s: IMU reads ω = [0, 0, r], f = ω×v − Rᵀg = [0, r u, −g]
    u, r, g = 0.5, 0.2, 9.81
    x = np.zeros(15)
    x[6] = u
    dt = 0.001
    for _ in range(2000):
        x = integrate(x, (0.0, 0.0, r), (0.0, r * u, -g), dt, g)
    t = 2.0
    np.testing.assert_allclose(x[:3], [u / r * math.sin(r * t), u / r * (1 - math.cos(r * t)), 0.0], atol=1e-7)
    np.testing.assert_allclose(x[3:9], [0, 0, r * t, u, 0, 0], atol=1e-9)


def test_depth_model_jacobian_and_value():
    model = DepthModel(DepthSpec(position_m=np.array([0.2, -0.1, 0.15]), surface_z_m=-1.0))
    x = np.zeros(15)
    x[:6] = [1.0, 2.0, 1.5, 0.2, -0.3, 1.0]
    H = model.H(x)
    h = 1e-6
    for j in range(15):
        d = np.zeros(15)
        d[j] = h
        assert H[0, j] == pytest.approx(((model.hx(x + d) - model.hx(x - d)) / (2 * h))[0], abs=1e-9)
    level = np.zeros(15)
    level[2] = 1.5
    assert model.hx(level)[0] == pytest.approx(1.5 + 0.15 + 1.0, abs=1e-15)


def test_angle_residuals_wrap():
    z = np.array([0, 0, 0, 0.0, 0.0, math.pi - 0.01])
    hx = np.array([0, 0, 0, 0.0, 0.0, -math.pi + 0.01])
    np.testing.assert_allclose(pose_residual(z, hx), [0, 0, 0, 0, 0, -0.02], atol=1e-12)
    for a in np.linspace(-12, 12, 97):
        assert wrap(a) == wrap_angle(a)  # the scalar fast path is the array version's bit for bit
    assert wrap(math.pi) == math.pi and wrap(-math.pi) == math.pi


def test_imu_buffer_mean_is_exact_for_a_piecewise_linear_signal():
    buf = ImuBuffer()

    def u(t):
        return tuple(0.1 * (j + 1) + (j - 2.5) * t for j in range(6))

    times = [0.0025 * k for k in range(12)]
    for t in times[:5] + times[6:] + [times[5]]:  # one out of order
        buf.add(t, u(t))
    for a, b in ((0.001, 0.02), (0.0, 0.0275), (0.0051, 0.0052)):
        np.testing.assert_allclose(buf.mean(a, b), u(0.5 * (a + b)), atol=1e-14)
    buf.prune(0.011)
    np.testing.assert_allclose(buf.mean(0.011, 0.026), u(0.0185), atol=1e-14)
    last = times[-1]
    np.testing.assert_allclose(buf.mean(0.03, 0.05), u(last), atol=1e-14)  # held after the last sample
    a = 0.026  # part linear, part held: (∫ₐ^last u + u(last)(b − last)) / (b − a)
    mixed = (np.array(u(0.5 * (a + last))) * (last - a) + np.array(u(last)) * (0.05 - last)) / (0.05 - a)
    np.testing.assert_allclose(buf.mean(a, 0.05), mixed, atol=1e-14)


# --- accuracy and consistency ---------------------------------------------------------------
def test_circle_accuracy_and_yaw_wrap(cfg):
    # t = 7..12 s of the circle: ψ = π/2 + ωt crosses ±π at t ≈ 9.4 s
    est, _, rows = simulate(cfg, duration=5.0, t0=7.0, seed=2)
    e = errors(rows, 8.0)
    assert math.sqrt(np.mean(np.sum(e[:, :3] ** 2, axis=1))) <= 0.005  # RMS position ≤ 5 mm
    assert math.degrees(math.sqrt(np.mean(e[:, 5] ** 2))) <= 0.3  # RMS yaw ≤ 0.3°
    assert math.sqrt(np.mean(np.sum(e[:, 6:9] ** 2, axis=1))) <= 0.02  # RMS velocity ≤ 2 cm/s
    assert all(st.health == HEALTH_OK and st.sensor_flags == 0 for t, _, _, st in rows if t >= 7.1)
    yaw = [st.eta[5] for t, _, _, st in rows]
    assert min(yaw) < -3.0 and max(yaw) > 3.0  # the output wrapped and stayed right
    assert est.counters["arm"]["rejected"] == 0 and est.counters["arm"]["late"] == 0


def test_nees_inside_chi_square_band_over_30_runs(cfg):
    """Average NEES of the full 15-state at 1, 2, 3 s, over 30 seeded runs with the initial error
    drawn from P₀ and the truth's IMU biases from their turn-on distribution."""
    runs, checks = 30, (1.0, 2.0, 3.0)
    eps = np.zeros((runs, len(checks)))
    for r in range(runs):
        rng = np.random.default_rng(500 + r)
        t0 = rng.uniform(0.0, 40.0)  # anywhere on the circle
        suite = SensorSuite(cfg, seed=r)
        est = make_estimator(cfg, "ekf")
        e0, ed0, edd0 = circle_with_wobble(t0)
        nu0, _ = body_motion(e0, ed0, edd0)
        d = rng.multivariate_normal(np.zeros(9), est.P0[:9, :9])
        est.reset(e0 - d[:6], np.concatenate([nu0[:3] - d[6:9], np.zeros(3)]), t0)
        biases = []
        c = 0
        for k in range(601):
            t = t0 + 0.005 * k
            eta, eta_d, eta_dd = circle_with_wobble(t)
            nu, nu_dot = body_motion(eta, eta_d, eta_dd)
            ms = suite.sample(t, eta, nu, nu_dot)
            biases.append((t, suite.imu.gyro_bias.copy(), suite.imu.accel_bias.copy()))
            est.step(t, [m for m in ms if isinstance(m, ArmJoints)], [m for m in ms if isinstance(m, ImuSample)],
                     [m for m in ms if isinstance(m, DepthSample)])
            if c < len(checks) and k == round(checks[c] / 0.005):
                tf, x, P = est.posterior()
                et, edt, eddt = circle_with_wobble(tf)
                nut, _ = body_motion(et, edt, eddt)
                _, bg, ba = min(biases, key=lambda b: abs(b[0] - tf))  # bias of the IMU sample at t_f
                eps[r, c] = nees(state_error(np.concatenate([et, nut[:3], bg, ba]), x), P)
                c += 1
    lo, hi = anees_band(15, runs)
    anees = eps.mean(axis=0)
    assert np.all((lo <= anees) & (anees <= hi)), f"ANEES {anees} outside [{lo:.2f}, {hi:.2f}]"


def test_ukf_and_ekf_agree(cfg):
    _, _, ekf = simulate(cfg, "ekf", seed=3, duration=1.5)
    _, _, ukf = simulate(cfg, "ukf", seed=3, duration=1.5)
    for (t, _, _, a), (_, _, _, b) in zip(ekf, ukf):
        if t >= 0.5:
            assert np.max(np.abs(a.eta[:3] - b.eta[:3])) < 5e-4
            assert abs(wrap(a.eta[5] - b.eta[5])) < 1e-4


# --- degradation ----------------------------------------------------------------------------
def test_arm_dropout_coasts_stale_and_reconverges(cfg):
    est, _, rows = simulate(cfg, seed=4, duration=7.0, faults=lambda s: s.dropout("arm", 2.0, 4.0))
    by_t = {round(t, 3): (eta, st) for t, eta, _, st in rows}
    for t, eta, _, st in rows:
        err = np.linalg.norm(eta[:3] - st.eta[:3])
        if 2.2 <= t < 4.0:
            assert st.health == HEALTH_DEGRADED and st.sensor_flags & FLAG_ARM_STALE
            assert err < 0.01  # coasting on IMU and depth
        if t >= 6.0:  # within 2 s after the arm is back
            assert st.health == HEALTH_OK and st.sensor_flags == 0
            assert err < 0.002
    assert by_t[1.9][1].health == HEALTH_OK


def test_long_arm_dropout_turns_bad(cfg):
    bad_after = cfg.section("estimator").number("arm_bad_s")
    _, _, rows = simulate(cfg, seed=5, duration=5.5, faults=lambda s: s.dropout("arm", 1.0, 10.0))
    last_arm = 1.0 - 0.01  # last sample before the window
    for t, _, _, st in rows:
        if t > last_arm + bad_after + 0.02:
            assert st.health == HEALTH_BAD and st.sensor_flags & FLAG_ARM_STALE
        elif 1.2 < t < last_arm + bad_after - 0.05:
            assert st.health == HEALTH_DEGRADED


def test_joint_glitch_is_rejected(cfg):
    glitch = lambda s: s.glitch_joint(0, 2.0, math.radians(20.0))  # noqa: E731
    est, _, rows = simulate(cfg, seed=6, duration=3.0, faults=glitch)
    _, _, plain = simulate(cfg, seed=6, duration=3.0)
    assert est.counters["arm"]["rejected"] == 1
    assert est.last_nis["arm"] < 1e3  # later samples fit again
    dev = max(np.max(np.abs(a.eta[:3] - b.eta[:3])) for (_, _, _, a), (_, _, _, b) in zip(rows, plain))
    assert dev < 1e-3
    assert all(st.health == HEALTH_OK for t, _, _, st in rows if t > 0.1)


def test_imu_dropout_turns_stale_then_bad(cfg):
    tu = cfg.section("estimator")
    stale, bad = tu.number("imu_stale_s"), tu.number("imu_bad_s")
    _, _, rows = simulate(cfg, seed=7, duration=2.0, faults=lambda s: s.dropout("imu", 1.0, 5.0))
    for t, _, _, st in rows:
        age = t - (1.0 - 0.0025)
        if stale + 0.005 < age < bad - 0.005:
            assert st.health == HEALTH_DEGRADED and st.sensor_flags & FLAG_IMU_STALE
        elif age > bad + 0.005:
            assert st.health == HEALTH_BAD


def test_imu_silence_coasts_with_a_growing_covariance_and_the_arm_is_taken_back(cfg):
    """While the IMU is silent the prediction runs on the held signal with the coasting noise, so
    the position and velocity σ grow as the unknown input says; when it is back, the arm is fused
    again (no rejection streak, no re-acquisition) and the estimate returns to ok."""
    est, _, rows = simulate(cfg, seed=9, duration=2.5, faults=lambda s: s.dropout("imu", 1.0, 1.15))
    sig = {round(t, 3): st.sigma_eta for t, _, _, st in rows}
    health = {round(t, 3): st.health for t, _, _, st in rows}
    assert health[1.1] == HEALTH_DEGRADED and health[2.5] == HEALTH_OK
    assert sig[1.15][0] > 2.0 * sig[0.95][0]  # the covariance grew while coasting (without: ×0.93)
    assert est.counters["arm"]["rejected"] == 0 and est.reacquisitions == 0
    err = max(np.max(np.abs(eta[:3] - st.eta[:3])) for t, eta, _, st in rows if t > 0.2)
    assert err < 0.01


def test_depth_dropout_flags_but_does_not_degrade(cfg):
    _, _, rows = simulate(cfg, seed=8, duration=2.0, faults=lambda s: s.dropout("depth", 0.5, 5.0))
    st = rows[-1][3]
    assert st.sensor_flags == FLAG_DEPTH_STALE and st.health == HEALTH_OK


def test_reacquires_after_persistent_rejection(cfg):
    n = cfg.section("estimator").number("reacquire_after_rejections")
    off = np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.0])  # 10 σ of P₀ off: every arm sample is gated out
    est, _, rows = simulate(cfg, seed=9, duration=1.0, eta_offset=off)
    assert est.reacquisitions == 1 and est.counters["arm"]["rejected"] == n - 1
    t, eta, _, st = rows[-1]
    assert np.linalg.norm(eta[:3] - st.eta[:3]) < 0.005


def test_starts_itself_from_the_first_arm_sample(cfg):
    est, _, rows = simulate(cfg, seed=10, duration=1.0, reset=False)
    assert rows[0][3].health == HEALTH_BAD
    t, eta, _, st = rows[-1]
    assert st.health == HEALTH_OK and np.linalg.norm(eta[:3] - st.eta[:3]) < 0.005


def test_late_and_non_finite_samples_are_counted_and_dropped(cfg):
    def inject(t):  # at t = 0.4 s: an arm sample from long ago, NaN joints and a NaN gyro sample
        if abs(t - 0.4) < 1e-9:
            return ([ArmJoints(seq=1, t_sample=0.1, t_publish=t, joints=np.zeros(6)),
                     ArmJoints(seq=2, t_sample=t - 0.003, t_publish=t, joints=np.full(6, np.nan))],
                    [ImuSample(seq=1, t_sample=t - 0.001, t_publish=t, gyro=np.array([np.nan, 0, 0]))])
        return [], []

    est, _, rows = simulate(cfg, seed=11, duration=0.6, inject=inject)
    _, _, plain = simulate(cfg, seed=11, duration=0.6)
    assert est.counters["arm"]["late"] == 1 and est.counters["arm"]["invalid"] == 1
    assert est.counters["imu"]["invalid"] == 1
    for (_, _, _, a), (_, _, _, b) in zip(rows, plain):  # as if they had never arrived
        np.testing.assert_array_equal(a.eta, b.eta)


def test_a_long_gap_costs_a_bounded_number_of_predictions(cfg):
    est, _, rows = simulate(cfg, seed=14, duration=0.3)
    calls = []
    predict = est.core.predict
    est.core.predict = lambda *a: (calls.append(a), predict(*a))
    pending = len(est._events)  # samples inside the fusion delay: one prediction each, then the gap
    st = est.step(rows[-1][0] + 100.0)  # the loop was paused for 100 s: no data at all
    # + 1: the gap is split once more where the measured IMU input ends (the rest coasts)
    assert len(calls) <= est.MAX_PIECES + pending + 1
    coasting = [c for c in calls if len(c) == 4 and c[3] is not None]
    assert coasting and all(c[3].accel == cfg.section("estimator").number("coast_accel_sigma_m_s2") for c in coasting)
    assert st.health == HEALTH_BAD and st.sensor_flags & FLAG_ARM_STALE and st.sensor_flags & FLAG_IMU_STALE


# --- interface ------------------------------------------------------------------------------
def test_estimate_message_round_trip(cfg):
    est, _, rows = simulate(cfg, seed=12, duration=0.3)
    t, _, _, st = rows[-1]
    msg = decode(est.to_message(42, t + 0.001).encode(), Estimate)
    assert msg.seq == 42 and msg.t_sample == t and msg.t_publish == t + 0.001
    np.testing.assert_array_equal(msg.eta, st.eta)
    np.testing.assert_array_equal(msg.nu, st.nu)
    np.testing.assert_array_equal(msg.sigma_eta, st.sigma_eta)
    assert msg.health == st.health and msg.sensor_flags == st.sensor_flags
    # before the first step the message is still valid (finite), and says BAD
    fresh = make_estimator(cfg, "ekf")
    m0 = decode(fresh.to_message(0, 0.0).encode(), Estimate)
    assert m0.health == HEALTH_BAD and m0.sensor_flags == FLAG_ARM_STALE | FLAG_IMU_STALE | FLAG_DEPTH_STALE


def test_truth_estimator_passes_truth_through(cfg):
    est = make_estimator(cfg, "truth")
    assert est.step(0.0).health == HEALTH_BAD
    truth = SimTruth(t_sample=0.1, eta=np.array([1, 2, 3, 0.1, 0.2, 4.0]), nu=np.arange(6.0))
    st = est.step(0.1, [], [], [], truth=truth)
    np.testing.assert_allclose(st.eta, [1, 2, 3, 0.1, 0.2, 4.0 - 2 * math.pi], atol=1e-15)
    np.testing.assert_array_equal(st.nu, np.arange(6.0))
    assert st.health == HEALTH_OK
    assert est.step(0.2).health == HEALTH_DEGRADED
    assert decode(est.to_message(1, 0.2).encode(), Estimate).eta[0] == 1.0


def test_make_estimator_kinds_and_errors(cfg):
    assert make_estimator(cfg).kind == "ekf"  # the config's default
    assert make_estimator(cfg, "ukf").kind == "ukf"
    with pytest.raises(ValueError, match="unknown estimator kind 'kf'; known: ekf, ukf, truth"):
        make_estimator(cfg, "kf")
    with pytest.raises(ConfigError, match="estimator.kind must be one of ekf, ukf, truth, got 'pf'"):
        make_estimator(with_raw(cfg, "estimator", kind="pf"))
    with pytest.raises(ConfigError, match="estimator.arm_bad_s = 0.05 must be ≥ arm_stale_s = 0.1"):
        make_estimator(with_raw(cfg, "estimator", arm_bad_s=0.05))
    with pytest.raises(ConfigError, match="fusion_delay_s = 0.002 s is shorter than sensors.depth.latency_s"):
        make_estimator(with_raw(cfg, "estimator", fusion_delay_s=0.002))


def test_missing_sections_take_defaults(cfg):
    raw = {k: v for k, v in cfg.raw.items() if k not in ("arm", "sensors", "estimator")}
    bare = replace(cfg, raw=raw)
    _, _, rows = simulate(bare, seed=13, duration=1.0)
    t, eta, _, st = rows[-1]
    assert st.health == HEALTH_OK and np.linalg.norm(eta[:3] - st.eta[:3]) < 0.005


def test_a_prediction_at_pitch_90_deg_makes_the_estimate_bad_not_a_crash(cfg, monkeypatch):
    """The Euler-angle state is undefined at pitch ±90° (a tumbled vehicle): the prediction refuses it
    with SingularityError. The filter answers a bad estimate (thrusters neutral) and starts again
    from the next arm pose, instead of raising out of the loop."""
    from rov_hil.errors import SingularityError
    from rov_hil.estimation import backends

    refuse = {"now": False}
    original = backends.EkfCore.predict

    def predict(self, *args, **kwargs):
        if refuse["now"]:
            raise SingularityError("estimator state: Euler-angle singularity (test)")
        return original(self, *args, **kwargs)

    monkeypatch.setattr(backends.EkfCore, "predict", predict)

    def inject(t):
        refuse["now"] = 1.0 <= t < 1.02
        return [], []

    est, _, rows = simulate(cfg, seed=8, duration=2.5, inject=inject)
    assert est.singularities >= 1
    bad = [t for t, _, _, st in rows if st.health == HEALTH_BAD and t > 0.1]
    assert bad and 1.0 <= bad[0] < 1.02  # bad from the refused prediction on, not before
    late = [(t, eta, st) for t, eta, _, st in rows if t >= 2.0]
    assert all(st.health != HEALTH_BAD for _, _, st in late)  # started again from the arm
    assert max(np.linalg.norm(eta[:3] - st.eta[:3]) for _, eta, st in late) < 0.01


def test_chi_square_quantiles_are_scipy_stats_own():
    """The gates' and the NEES band's quantiles equal scipy.stats.chi2.ppf bit for bit."""
    from scipy.stats import chi2

    from rov_hil.estimation import chi_square

    for p in (0.025, 0.5, 0.95, 0.975, 0.9999, 1.0 - 1e-12):
        for dof in (1, 2, 3, 6, 15, 600, 15000):
            assert chi_square.quantile(p, dof) == float(chi2.ppf(p, dof)), (p, dof)
    for bad in ((0.0, 6), (1.0, 6), (0.5, 0), (float("nan"), 1)):
        with pytest.raises(ValueError, match="χ² quantile"):
            chi_square.quantile(*bad)
