import math

import numpy as np
import pytest

from rov_hil.errors import SingularityError
from rov_hil.kinematics import (
    jacobian, jacobian_dot, jacobian_inv, pose_error, quaternion_zyx, rotation_zyx, skew, t_theta, t_theta_inv,
    wrap_angle,
)


def random_pose(rng):
    return np.r_[rng.uniform(-3, 3, 3), rng.uniform(-1.0, 1.0), rng.uniform(-1.2, 1.2), rng.uniform(-math.pi, math.pi)]


def test_rotation_is_orthonormal_with_unit_determinant(rng):
    for _ in range(50):
        R = rotation_zyx(*rng.uniform(-3, 3, 3))
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)


def test_rotation_matches_product_of_elementary_rotations(rng):
    phi, theta, psi = rng.uniform(-1, 1, 3)
    def rx(a): return np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
    def ry(a): return np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])
    def rz(a): return np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
    np.testing.assert_allclose(rotation_zyx(phi, theta, psi), rz(psi) @ ry(theta) @ rx(phi), atol=1e-14)


def test_quaternion_is_the_rotation_body_to_ned(rng):
    for phi, theta, psi in rng.uniform([-math.pi, -1.5, -math.pi], [math.pi, 1.5, math.pi], (200, 3)):
        w, x, y, z = quaternion_zyx(phi, theta, psi)
        assert math.isclose(w * w + x * x + y * y + z * z, 1.0, abs_tol=1e-14)
        # R(q) of a Hamilton unit quaternion (Fossen 2021 eq. 2.72) against R_zyx (eq. 2.18)
        rq = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                       [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                       [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
        np.testing.assert_allclose(rq, rotation_zyx(phi, theta, psi), atol=1e-12)


def test_skew_is_cross_product(rng):
    a, b = rng.normal(size=3), rng.normal(size=3)
    np.testing.assert_allclose(skew(a) @ b, np.cross(a, b), atol=1e-14)


def test_t_theta_inverse_closed_form(rng):
    for _ in range(20):
        phi, theta = rng.uniform(-1.4, 1.4, 2)
        np.testing.assert_allclose(t_theta(phi, theta) @ t_theta_inv(phi, theta), np.eye(3), atol=1e-12)


def test_jacobian_inverse(rng):
    eta = random_pose(rng)
    np.testing.assert_allclose(jacobian(eta) @ jacobian_inv(eta), np.eye(6), atol=1e-12)


def test_jacobian_dot_against_finite_differences(rng):
    for _ in range(20):
        eta = random_pose(rng)
        nu = rng.normal(size=6)
        eta_dot = jacobian(eta) @ nu
        h = 1e-6
        fd = (jacobian(eta + h * eta_dot) - jacobian(eta - h * eta_dot)) / (2 * h)
        np.testing.assert_allclose(jacobian_dot(eta, nu), fd, atol=1e-7)


def test_singularity_is_refused():
    with pytest.raises(SingularityError, match="pitch near"):
        t_theta(0.1, math.pi / 2)
    with pytest.raises(SingularityError):
        jacobian(np.array([0, 0, 0, 0, -math.pi / 2, 0.0]))


def test_wrap_angle_range_and_values():
    assert wrap_angle(math.pi) == pytest.approx(math.pi)
    assert wrap_angle(-math.pi) == pytest.approx(math.pi)
    assert wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    w = wrap_angle(np.linspace(-20, 20, 1001))
    assert np.all(w > -math.pi) and np.all(w <= math.pi)
    np.testing.assert_allclose(np.cos(w), np.cos(np.linspace(-20, 20, 1001)), atol=1e-12)


def test_pose_error_wraps_only_angles():
    e = pose_error([10.0, 0, 0, 0, 0, math.pi - 0.1], [0.0, 0, 0, 0, 0, -math.pi + 0.1])
    assert e[0] == 10.0
    assert e[5] == pytest.approx(-0.2)
