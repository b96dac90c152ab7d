"""Simulated sensors: models, rates, time stamps, seeding, faults."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from firmware_sim.inprocess import create
from firmware_sim.sensors import LeakDetectorSim, SensorSuite, quantize_angles, sensor_depth, specific_force
from rov_hil.arm import ArmGeometry
from rov_hil.config import config_root, load_vehicle
from rov_hil.contract.messages import ArmJoints, DepthSample, ImuSample, decode, neutral_command
from rov_hil.errors import ConfigError
from rov_hil.estimation.specs import SensorSpecs
from rov_hil.kinematics import rotation_zyx, wrap_angle

G = 9.81


@pytest.fixture(scope="module")
def cfg():
    return load_vehicle()


def cfg_text() -> str:
    return config_root().joinpath("vehicles", "bluerov2_heavy.toml").read_text()


def quiet_specs(cfg) -> SensorSpecs:
    """The configured sensors with every noise and bias switched off."""
    s = SensorSpecs.from_config(cfg)
    imu = replace(s.imu, gyro_noise_density=0.0, accel_noise_density=0.0, gyro_bias_walk=0.0,
                  accel_bias_walk=0.0, gyro_bias_sigma=0.0, accel_bias_sigma=0.0)
    return SensorSpecs(replace(s.arm, noise_rad=0.0), imu, replace(s.depth, noise_m=1e-300))


def run(suite, duration, dt=0.005, eta=None, nu=None, nu_dot=None):
    eta = np.array([1.0, 0.5, 1.0, 0.0, 0.0, 0.3]) if eta is None else eta
    nu = np.zeros(6) if nu is None else nu
    nu_dot = np.zeros(6) if nu_dot is None else nu_dot
    out = []
    for k in range(int(round(duration / dt)) + 1):
        out += [(k * dt, m) for m in suite.sample(k * dt, eta, nu, nu_dot)]
    return out


def of(samples, cls):
    return [m for _, m in samples if isinstance(m, cls)]


# --- measurement functions: closed forms ----------------------------------------------------
def test_specific_force_at_rest_is_minus_gravity_in_body():
    # level: the accelerometer reads −g along body z (FRD, z down)
    np.testing.assert_allclose(specific_force(np.zeros(6), np.zeros(6), np.zeros(6), G), [0, 0, -G], atol=1e-15)
    # pitched nose-up by θ: f = −Rᵀ g_n = g [sin θ, 0, −cos θ]
    th = 0.3
    f = specific_force([0, 0, 0, 0, th, 1.2], np.zeros(6), np.zeros(6), G)
    np.testing.assert_allclose(f, [G * math.sin(th), 0.0, -G * math.cos(th)], atol=1e-14)


def test_specific_force_has_transport_term():
    # steady turn: u = 0.5 m/s forward, r = 0.2 rad/s yaw rate → ω × v = [0, 0.1, 0] (centripetal)
    nu = np.array([0.5, 0, 0, 0, 0, 0.2])
    f = specific_force(np.zeros(6), nu, np.zeros(6), G)
    np.testing.assert_allclose(f, [0.0, 0.1, -G], atol=1e-15)
    # and v̇ adds one-for-one
    f2 = specific_force(np.zeros(6), nu, np.array([0.3, -0.2, 0.1, 0, 0, 0]), G)
    np.testing.assert_allclose(f2 - f, [0.3, -0.2, 0.1], atol=1e-15)


def test_quantization_is_nearest_count_and_wrapped():
    step = 2 * math.pi / 2**14
    q = np.array([0.0, 0.4 * step, 0.6 * step, -2.5 * step + 1e-9, math.pi - 0.1 * step, 3 * math.pi])
    out = quantize_angles(q, step)
    np.testing.assert_allclose(out / step, np.round(out / step), atol=1e-9)  # whole counts
    assert np.all(out > -math.pi) and np.all(out <= math.pi)
    np.testing.assert_allclose(out[:4] / step, [0, 0, 1, -2], atol=1e-9)
    assert np.max(np.abs(wrap_angle(out - q))) <= 0.5 * step + 1e-12


def test_sensor_depth_with_lever_arm():
    eta = np.array([0.0, 0.0, 2.0, 0.0, 0.2, 0.0])
    r = np.array([0.3, 0.0, 0.0])  # 0.3 m forward: pitching nose-up raises it by 0.3 sin θ
    assert sensor_depth(eta, r, -1.0) == pytest.approx(3.0 - 0.3 * math.sin(0.2), abs=1e-15)


# --- rates, time stamps, latency ------------------------------------------------------------
def test_each_sensor_at_its_own_rate_and_grid(cfg):
    specs = SensorSpecs.from_config(cfg)
    out = run(SensorSuite(cfg, seed=0), 1.0)
    for cls, spec in ((ImuSample, specs.imu), (ArmJoints, specs.arm), (DepthSample, specs.depth)):
        ts = np.array([m.t_sample for m in of(out, cls)])
        expected = np.arange(spec.phase_s, 1.0 - spec.latency_s + 1e-9, 1.0 / spec.rate_hz)
        np.testing.assert_allclose(ts, expected, atol=1e-12)
        seqs = [m.seq for m in of(out, cls)]
        assert seqs == list(range(1, len(seqs) + 1))


def test_latency_publication_and_delivery(cfg):
    specs = SensorSpecs.from_config(cfg)
    out = run(SensorSuite(cfg, seed=0), 0.5)
    for t_call, m in out:
        lat = {ImuSample: specs.imu.latency_s, ArmJoints: specs.arm.latency_s,
               DepthSample: specs.depth.latency_s}[type(m)]
        assert m.t_publish - m.t_sample == pytest.approx(lat, abs=1e-12)
        assert m.t_publish <= t_call + 1e-12  # never delivered before its publication time
        assert t_call - m.t_publish < 0.005 + 1e-12  # delivered at the first call after it
    pubs = [m.t_publish for _, m in out]
    assert pubs == sorted(pubs)
    # payloads encode and decode unchanged
    m = of(out, ArmJoints)[3]
    np.testing.assert_array_equal(decode(m.encode(), ArmJoints).joints, m.joints)


def test_truth_is_interpolated_between_calls(cfg):
    # constant heave w = 0.4 m/s, called every 10 ms: depth at every 40 ms grid point is exact
    specs = quiet_specs(cfg)
    suite = SensorSuite(cfg, seed=0, specs=specs)
    got = []
    for k in range(101):
        t = 0.01 * k
        eta = np.array([0.0, 0.0, 0.5 + 0.4 * t, 0.0, 0.0, 0.0])
        got += [m for m in suite.sample(t, eta, np.array([0, 0, 0.4, 0, 0, 0]), np.zeros(6))
                if isinstance(m, DepthSample)]
    for m in got:
        assert m.depth == pytest.approx(0.5 + 0.4 * m.t_sample - specs.depth.surface_z_m, abs=1e-12)


# --- values ---------------------------------------------------------------------------------
def test_arm_encoders_give_the_pose_to_a_count(cfg):
    specs = quiet_specs(cfg)
    geom = ArmGeometry.from_config(cfg)
    eta = np.array([2.0, -1.0, 1.5, 0.05, -0.04, 2.5])
    arm = of(run(SensorSuite(cfg, seed=0, specs=specs), 0.1, eta=eta), ArmJoints)
    assert arm
    q_true = geom.inverse(eta)
    step = specs.arm.step_rad
    for m in arm:
        assert np.max(np.abs(wrap_angle(m.joints - q_true))) <= 0.5 * step + 1e-12
        # a count at ≤ 10 m lever: the pose is right to millimetres
        assert np.max(np.abs(geom.forward(m.joints)[:3] - eta[:3])) < 5e-3


def test_imu_noise_and_bias_statistics(cfg):
    spec = SensorSpecs.from_config(cfg).imu
    suite = SensorSuite(cfg, seed=7)
    b0g, b0a = suite.imu.gyro_bias.copy(), suite.imu.accel_bias.copy()
    n = 8000
    gyro = np.empty((n, 3))
    accel = np.empty((n, 3))
    bias = np.empty((n + 1, 3))
    bias[0] = b0g
    from firmware_sim.sensors import _Truth  # the IMU model alone, at rest, level

    rest = _Truth(0.0, np.zeros(6), np.zeros(6), np.zeros(6))
    for k in range(n):
        bg, ba = suite.imu.gyro_bias.copy(), suite.imu.accel_bias.copy()
        g, a = suite.imu.measure(rest)
        gyro[k], accel[k] = g - bg, a - ba - np.array([0, 0, -cfg.params.g])
        bias[k + 1] = suite.imu.gyro_bias
    sigma_g = spec.gyro_noise_density * math.sqrt(spec.rate_hz)  # σ = N √f_s
    sigma_a = spec.accel_noise_density * math.sqrt(spec.rate_hz)
    # sample std of 3·8000 normal draws is within 2 % of σ with overwhelming probability
    assert np.std(gyro) == pytest.approx(sigma_g, rel=0.02)
    assert np.std(accel) == pytest.approx(sigma_a, rel=0.02)
    steps = np.diff(bias, axis=0)
    assert np.std(steps) == pytest.approx(spec.gyro_bias_walk * math.sqrt(1 / spec.rate_hz), rel=0.02)
    assert not np.allclose(b0g, 0.0) and not np.allclose(b0a, 0.0)  # turn-on biases drawn


def test_imu_noise_drawn_in_blocks_is_the_per_sample_sequence(cfg):
    """The IMU draws its noise NOISE_BLOCK samples at a time: the measurements are those of twelve
    draws per sample from the same generator, m = ([ω; f] + b) + σ n, b ← b + K √Δt n', across the
    block boundaries."""
    from firmware_sim.sensors import NOISE_BLOCK, ImuSim, _Truth

    spec = SensorSpecs.from_config(cfg).imu
    imu = ImuSim(spec, np.random.default_rng(11), cfg.params.g)
    rng = np.random.default_rng(11)  # the oracle: the same stream, drawn sample by sample
    bias = np.r_[rng.normal(0.0, spec.gyro_bias_sigma, 3), rng.normal(0.0, spec.accel_bias_sigma, 3)]
    white = np.repeat([spec.gyro_noise_density, spec.accel_noise_density], 3) * math.sqrt(spec.rate_hz)
    walk = np.repeat([spec.gyro_bias_walk, spec.accel_bias_walk], 3) * math.sqrt(1.0 / spec.rate_hz)
    state = np.random.default_rng(12)
    for _ in range(2 * NOISE_BLOCK + 5):
        eta, nu, nu_dot = state.normal(0, 0.3, 6), state.normal(0, 0.5, 6), state.normal(0, 1.0, 6)
        gyro, accel = imu.measure(_Truth(0.0, eta.tolist(), nu.tolist(), nu_dot.tolist()))
        n = rng.standard_normal(12)
        clean = np.r_[nu[3:], specific_force(eta, nu, nu_dot, cfg.params.g)]
        np.testing.assert_array_equal(np.r_[gyro, accel], (clean + bias) + white * n[:6])
        bias = bias + walk * n[6:]


# --- seeding and faults ---------------------------------------------------------------------
def _joints(samples):
    return {round(m.t_sample, 9): m.joints for m in of(samples, ArmJoints)}


def test_same_seed_same_data_other_seed_other_data(cfg):
    a = of(run(SensorSuite(cfg, seed=3), 0.2), ImuSample)
    b = of(run(SensorSuite(cfg, seed=3), 0.2), ImuSample)
    c = of(run(SensorSuite(cfg, seed=4), 0.2), ImuSample)
    assert all(np.array_equal(x.accel, y.accel) and np.array_equal(x.gyro, y.gyro) for x, y in zip(a, b))
    assert not np.array_equal(a[0].accel, c[0].accel)


def test_arm_dropout_removes_a_window_and_leaves_other_streams_alone(cfg):
    plain = run(SensorSuite(cfg, seed=5), 0.6)
    faulty_suite = SensorSuite(cfg, seed=5)
    faulty_suite.dropout("arm", 0.2, 0.4)
    faulty = run(faulty_suite, 0.6)
    ts = [m.t_sample for m in of(faulty, ArmJoints)]
    assert ts and not any(0.2 <= t < 0.4 for t in ts)
    assert faulty_suite.dropped["arm"] == 20
    # after the window the arm noise continues as without the fault; the IMU is untouched
    p, f = _joints(plain), _joints(faulty)
    for t in ts:
        np.testing.assert_array_equal(p[round(t, 9)], f[round(t, 9)])
    for x, y in zip(of(plain, ImuSample), of(faulty, ImuSample)):
        np.testing.assert_array_equal(x.accel, y.accel)


def test_joint_glitch_hits_exactly_one_sample(cfg):
    plain = _joints(run(SensorSuite(cfg, seed=6), 0.3))
    suite = SensorSuite(cfg, seed=6)
    suite.glitch_joint(2, 0.105, math.radians(20.0))
    glitched = _joints(run(suite, 0.3))
    diffs = {t: wrap_angle(glitched[t] - plain[t]) for t in plain}
    hit = [t for t, d in diffs.items() if np.any(d != 0.0)]
    assert hit == [0.11]  # the first sample at or after 0.105 s
    d = diffs[0.11]
    assert d[2] == pytest.approx(math.radians(20.0), abs=SensorSpecs().arm.step_rad)
    assert np.all(np.delete(d, 2) == 0.0)


def test_fault_api_refuses_nonsense(cfg):
    suite = SensorSuite(cfg, seed=0)
    with pytest.raises(ValueError, match="unknown sensor 'gps'"):
        suite.dropout("gps", 0.0, 1.0)
    with pytest.raises(ValueError, match="t_end = 1.0 must be after t_start = 2.0"):
        suite.dropout("imu", 2.0, 1.0)
    with pytest.raises(ValueError, match="joint index 6 outside 0..5"):
        suite.glitch_joint(6, 0.0, 0.1)
    suite.dropout("imu", 0.0, 1.0)
    suite.clear_faults()
    assert of(run(suite, 0.05), ImuSample)


def test_pose_outside_workspace_gives_no_arm_sample(cfg):
    suite = SensorSuite(cfg, seed=0)
    out = run(suite, 0.1, eta=np.array([40.0, 0, 0, 0, 0, 0]))
    assert not of(out, ArmJoints) and of(out, ImuSample)
    assert suite.arm.ik_failures == 11  # grid points 0, 0.01, ..., 0.1 s


def test_rotation_is_seen_by_gyro_in_body_frame(cfg):
    specs = quiet_specs(cfg)
    nu = np.array([0, 0, 0, 0.1, -0.2, 0.3])
    eta = np.array([0, 0, 1.0, 0.1, 0.2, 0.3])
    imu = of(run(SensorSuite(cfg, seed=0, specs=specs), 0.02, eta=eta, nu=nu), ImuSample)
    for m in imu:
        np.testing.assert_allclose(m.gyro, nu[3:], atol=1e-15)
        R = rotation_zyx(*eta[3:])
        np.testing.assert_allclose(m.accel, -R.T @ [0, 0, cfg.params.g], atol=1e-14)


# --- the leak detector ----------------------------------------------------------------------
def test_leak_detector_reads_dry_on_its_grid_and_wet_from_the_next_sample(cfg):
    det = LeakDetectorSim(SensorSpecs.from_config(cfg).leak)  # 5 Hz, phase 0
    got = [m for k in range(1, 201) for m in det.sample(k * 0.005)]  # (0, 1] s at 200 Hz
    assert [m.t_sample for m in got] == pytest.approx([0.2, 0.4, 0.6, 0.8, 1.0], abs=1e-12)
    assert [m.seq for m in got] == [1, 2, 3, 4, 5] and not any(m.wet for m in got)
    assert all(m.t_publish == m.t_sample for m in got)
    det.set_wet(True, probe=2)
    assert det.sample(1.1) == []
    wet = det.sample(1.2)[0]
    assert wet.wet_mask == 0b100 and wet.t_sample == pytest.approx(1.2) and decode(wet.encode()) == wet
    det.set_wet(False, probe=2)
    assert det.sample(1.4)[0].wet_mask == 0
    with pytest.raises(ValueError, match="probe index 8 outside 0..7"):
        det.set_wet(True, probe=8)


def test_the_simulated_vehicle_has_a_leak_detector_with_or_without_sensors(cfg):
    dt = 1.0 / cfg.control_rate_hz
    sim = create(cfg, seed=0, sensors=None)  # truth only: the hull's detector is there all the same
    sim.activate()
    readings = []
    for k in range(200):  # 1 s
        t = k * dt
        readings += sim.read(t, dt).leak
        if k == 100:
            sim.set_leak(True)  # at t = 0.5 s, between two readings
        sim.write(t, dt, neutral_command(t))
    assert [round(m.t_sample, 9) for m in readings] == [0.2, 0.4, 0.6, 0.8]
    assert [m.wet for m in readings] == [False, False, True, True]  # from the next sample on


def test_leak_detector_config(cfg, tmp_path):
    text = cfg_text()
    off = tmp_path / "dry.toml"
    off.write_text(text.replace("[sensors.leak]\n", "[sensors.leak]\nenabled = false\n", 1).replace(
        "enabled = true                           # [-] the vehicle carries a leak detector\n", "", 1))
    sim = create(load_vehicle(off), sensors=None)
    assert sim.leak is None
    with pytest.raises(RuntimeError, match="no leak detector"):
        sim.set_leak(True)
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("rate_hz = 5.0 ", "rate_hz = 0.0 ", 1))
    with pytest.raises(ConfigError, match="sensors.leak.rate_hz: 0.0 must be > 0.0"):
        SensorSpecs.from_config(load_vehicle(bad))
