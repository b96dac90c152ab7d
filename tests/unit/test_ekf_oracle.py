"""The project's EKF against filterpy's ``ExtendedKalmanFilter`` as its oracle.

The EKF holds its own x and P (the vehicle's install has no filterpy); its readable prediction must
be filterpy's ``predict`` with the strapdown mean, bit for bit, and its closed-form updates must
equal filterpy's Joseph-form ``update`` up to rounding, accepting and rejecting alike at the gate.
"""

import numpy as np
import pytest

from rov_hil import jit
from rov_hil.estimation.backends import EkfCore
from rov_hil.estimation.measurements import DepthModel, Measurement, pose_H, pose_hx, pose_residual
from rov_hil.estimation.process import N_STATE, ProcessNoise, integrate, transition_and_rate
from rov_hil.estimation.specs import DepthSpec

filterpy_kalman = pytest.importorskip("filterpy.kalman")

NOISE = ProcessNoise(1.7e-4, 6e-4, 1e-5, 1e-4)
G = 9.81


def _readable_core() -> EkfCore:
    old = jit.set_enabled(False)
    try:
        core = EkfCore(NOISE, G)
    finally:
        jit.set_enabled(old)
    assert core._kernels is None
    return core


def _oracle(x, P):
    kf = filterpy_kalman.ExtendedKalmanFilter(dim_x=N_STATE, dim_z=6)
    kf.x, kf.P = x.copy(), P.copy()
    return kf


def _random_state(rng):
    x = np.r_[rng.uniform(-3, 3, 3), rng.uniform(-0.5, 0.5, 2), rng.uniform(-3, 3), rng.normal(0, 0.5, 3),
              rng.normal(0, 0.01, 3), rng.normal(0, 0.05, 3)]
    A = rng.normal(0, 0.1, (N_STATE, N_STATE))
    return x, A @ A.T + 1e-4 * np.eye(N_STATE)


def test_the_new_core_starts_where_filterpys_did():
    core = _readable_core()
    np.testing.assert_array_equal(core.x, np.zeros(N_STATE))
    np.testing.assert_array_equal(core.P, np.eye(N_STATE))


def test_prediction_is_filterpys_bit_for_bit(rng):
    core = _readable_core()
    for _ in range(100):
        x, P = _random_state(rng)
        core.set_state(x, P)
        kf = _oracle(x, P)
        gyro, accel = rng.normal(0, 0.2, 3), rng.normal(0, 0.5, 3) + [0, 0, -G]
        dt = rng.uniform(0.001, 0.01)
        core.predict(gyro, accel, dt)
        kf.F, kf.Q, xdot = transition_and_rate(kf.x, gyro, accel, dt, G, NOISE)
        kf.x = integrate(kf.x, gyro, accel, dt, G, xdot)  # filterpy's predict_x, overridden as before
        kf.P = np.dot(kf.F, kf.P).dot(kf.F.T) + kf.Q  # filterpy's predict, line for line
        np.testing.assert_array_equal(core.x, kf.x)
        np.testing.assert_array_equal(core.P, kf.P)


def test_pose_and_depth_updates_equal_filterpys_joseph_form(rng):
    core = _readable_core()
    depth = DepthModel(DepthSpec(enabled=True, position_m=np.array([0.1, -0.05, 0.2]), noise_m=0.01))
    accepted = rejected = 0
    for i in range(200):
        x, P = _random_state(rng)
        core.set_state(x, P)
        kf = _oracle(x, P)
        if i % 2:
            B = rng.normal(0, 0.05, (6, 6))
            meas = Measurement(x[:6] + rng.normal(0, 0.3, 6), B @ B.T + 1e-4 * np.eye(6), "arm", 0.0)
            gate = 10.0 ** rng.uniform(0, 2)
            ok, d2 = core.update_pose(meas, gate)
            kf.update(meas.z, HJacobian=pose_H, Hx=pose_hx, R=meas.R, residual=pose_residual)
        else:
            meas = depth.measurement(float(depth.hx(x)[0] + rng.normal(0, 0.5)), 0.0)
            gate = 10.0 ** rng.uniform(-1, 1.5)
            ok, d2 = core.update(meas, depth.hx, depth.H, np.subtract, gate)
            kf.update(meas.z, HJacobian=depth.H, Hx=depth.hx, R=meas.R, residual=np.subtract)
        d2_oracle = float(kf.y @ kf.SI @ kf.y)
        assert d2 == pytest.approx(d2_oracle, rel=1e-9)
        assert ok == (d2_oracle <= gate)
        if ok:
            accepted += 1
            np.testing.assert_allclose(core.x, kf.x, rtol=0, atol=1e-10)
            np.testing.assert_allclose(core.P, kf.P, rtol=0, atol=1e-10)
        else:
            rejected += 1
            np.testing.assert_array_equal(core.x, x)  # the prior, untouched
            np.testing.assert_array_equal(core.P, P)
    assert accepted > 40 and rejected > 40  # both sides of the gate, for both measurements


def test_a_measurement_of_several_dimensions_is_refused_not_fused():
    core = _readable_core()
    meas = Measurement(np.zeros(3), np.eye(3), "other", 0.0)
    with pytest.raises(ValueError, match="scalar measurements"):
        core.update(meas, lambda x: x[:3], lambda x: np.eye(3, N_STATE), np.subtract, 10.0)
    np.testing.assert_array_equal(core.P, np.eye(N_STATE))
