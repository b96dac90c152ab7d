"""Passive arm: forward kinematics, Jacobians, inverse kinematics, degenerate geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import expm

from rov_hil.arm import DEFAULT_ARM, ArmGeometry, ArmIK, euler_zyx_from_rotation, rotation_log, wrap_joints
from rov_hil.config import Section, load_vehicle
from rov_hil.errors import ConfigError, SingularityError
from rov_hil.kinematics import pose_error, rotation_zyx, skew, wrap_angle


@pytest.fixture(scope="module")
def geom() -> ArmGeometry:
    return ArmGeometry.from_config(load_vehicle())


def random_workspace_poses(rng, n):
    """Poses inside the box the paper's scenarios need (with margin), any yaw."""
    return np.column_stack([
        rng.uniform(-3.3, 3.3, n), rng.uniform(-3.3, 3.3, n), rng.uniform(-0.3, 2.3, n),
        rng.uniform(-0.3, 0.3, n), rng.uniform(-0.3, 0.3, n), rng.uniform(-math.pi, math.pi, n),
    ])


def reference_forward(g: ArmGeometry, q) -> np.ndarray:
    """Independent route: 4×4 matrix exponentials of the twists (scipy expm), base-frame PoE."""
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = g.base_rotation, g.base_position
    for w, p, qi in zip(g.axes, g.points, q):
        xi = np.zeros((4, 4))
        xi[:3, :3] = skew(w)
        xi[:3, 3] = -np.cross(w, p)  # v = −ω × p for a revolute joint through p
        T = T @ expm(xi * qi)
    M = np.eye(4)
    M[:3, :3], M[:3, 3] = g.tip_home_rotation, g.tip_home_position
    Tm = np.eye(4)
    Tm[:3, :3], Tm[:3, 3] = g.mount_rotation, g.mount_position
    T = T @ M @ np.linalg.inv(Tm)
    return np.concatenate([T[:3, 3], euler_zyx_from_rotation(T[:3, :3])])


# --- forward kinematics ---------------------------------------------------------------------
def test_home_pose_closed_form(geom):
    # base (−4.5, 0, −1) + wrist (5, 0, 5) in the base frame; CO 0.25 m below the mount
    np.testing.assert_allclose(geom.forward(np.zeros(6)), [0.5, 0.0, 4.25, 0.0, 0.0, 0.0], atol=1e-15)


def test_single_joint_closed_forms(geom):
    # joint 1 (vertical through the base) by a: the vehicle turns about the base axis
    a = 0.7
    eta = geom.forward([a, 0, 0, 0, 0, 0])
    r = 5.0  # horizontal distance of the CO from the base axis at q = 0
    np.testing.assert_allclose(eta, [-4.5 + r * math.cos(a), r * math.sin(a), 4.25, 0, 0, a], atol=1e-14)
    # joint 6 (vertical through the mount and the CO): pure yaw
    np.testing.assert_allclose(geom.forward([0, 0, 0, 0, 0, a]), [0.5, 0, 4.25, 0, 0, a], atol=1e-14)


def test_forward_matches_matrix_exponential_route(geom):
    rng = np.random.default_rng(1)
    for q in rng.uniform(-math.pi, math.pi, (50, 6)):
        try:
            ref = reference_forward(geom, q)
        except SingularityError:
            continue
        np.testing.assert_allclose(pose_error(geom.forward(q), ref), 0.0, atol=1e-12)


def test_yaw_wraps_through_tip_joint(geom):
    q = np.zeros(6)
    for q6 in np.linspace(0.0, 4 * math.pi, 17):
        q[5] = q6
        assert geom.forward(q)[5] == pytest.approx(wrap_angle(q6), abs=1e-12)


# --- Jacobians ------------------------------------------------------------------------------
def test_pose_jacobian_matches_finite_differences(geom):
    rng = np.random.default_rng(2)
    h = 1e-6
    for eta in random_workspace_poses(rng, 20):
        q = geom.inverse(eta)
        eta0, J = geom.forward_with_jacobian(q)
        Jfd = np.empty((6, 6))
        for j in range(6):
            dq = np.zeros(6)
            dq[j] = h
            Jfd[:, j] = pose_error(geom.forward(q + dq), geom.forward(q - dq)) / (2 * h)
        np.testing.assert_allclose(J, Jfd, atol=2e-8)
        np.testing.assert_allclose(geom.pose_jacobian(q), J, atol=0)


def test_space_jacobian_matches_finite_differences(geom):
    rng = np.random.default_rng(3)
    h = 1e-6
    q = rng.uniform(-1, 1, 6)
    Js = geom.space_jacobian(q)
    R0, p0, _, _ = geom.transform(q)
    for j in range(6):
        dq = np.zeros(6)
        dq[j] = h
        Rp, pp, _, _ = geom.transform(q + dq)
        Rm, pm, _, _ = geom.transform(q - dq)
        np.testing.assert_allclose(Js[:3, j], (pp - pm) / (2 * h), atol=1e-8)
        # ω from the rotation increment: log(R(q+h) R(q−h)ᵀ) / 2h
        np.testing.assert_allclose(Js[3:, j], rotation_log(Rp @ Rm.T) / (2 * h), atol=1e-8)


# --- inverse kinematics ---------------------------------------------------------------------
def test_fk_ik_round_trip_random_workspace(geom):
    rng = np.random.default_rng(4)
    worst = 0.0
    for eta in random_workspace_poses(rng, 200):
        q = geom.inverse(eta)
        worst = max(worst, float(np.max(np.abs(pose_error(geom.forward(q), eta)))))
    assert worst < 1e-9


def test_ik_covers_paper_scenarios_with_warm_start(geom):
    ik = ArmIK(geom)
    # point-to-point: (0, 0, 0, ψ 0) → (3, 2.5, 2 m, ψ 1.0 rad), straight line
    for s in np.linspace(0.0, 1.0, 101):
        eta = np.array([3.0 * s, 2.5 * s, 2.0 * s, 0.0, 0.0, 1.0 * s])
        q = ik.solve(eta)
        assert np.max(np.abs(pose_error(geom.forward(q), eta))) < 1e-9
    # circle R = 3 m, z = 1 m, ψ = π/2 + ωt: two full turns, so yaw wraps twice
    ik.reset()
    omega = 0.5 / 3.0
    previous = None
    for t in np.arange(0.0, 2 * 2 * math.pi / omega, 0.1):
        eta = np.array([3 * math.cos(omega * t), 3 * math.sin(omega * t), 1.0, 0.0, 0.0,
                        wrap_angle(math.pi / 2 + omega * t)])
        q = ik.solve(eta)
        assert np.max(np.abs(pose_error(geom.forward(q), eta))) < 1e-9
        smin = np.linalg.svd(geom.space_jacobian(q), compute_uv=False)[-1]
        assert smin > 0.1  # far from any singularity along the whole circle
        if previous is not None:  # warm start follows one branch: joints move continuously
            assert np.max(np.abs(q - previous)) < 0.05
        previous = q
    assert abs(q[5] - ik.q[5]) == 0.0 and abs(q[5]) > 2 * math.pi  # the tip joint turned round


def test_ik_refuses_pose_outside_workspace(geom):
    with pytest.raises(SingularityError, match="did not converge"):
        geom.inverse([30.0, 0.0, 0.0, 0.0, 0.0, 0.0])


def test_ik_error_is_a_builtin_arithmetic_error(geom):
    with pytest.raises(ArithmeticError):
        geom.inverse([30.0, 0.0, 0.0, 0.0, 0.0, 0.0])


# --- degenerate geometry and singular poses -------------------------------------------------
def _table(**changes) -> dict:
    d = {k: v for k, v in DEFAULT_ARM.items()}
    d.update(changes)
    return d


class _Cfg:
    """Just enough of VehicleConfig for ArmGeometry.from_config."""

    def __init__(self, arm: dict):
        self.arm = arm

    def section(self, name, required=True):
        return Section(self.arm, name, "test")


def test_coincident_joint_axes_are_refused():
    axes = [list(a) for a in DEFAULT_ARM["joint_axes"]]
    points = [list(p) for p in DEFAULT_ARM["joint_points_m"]]
    axes[5], points[5] = [0.0, 0.0, 1.0], [0.0, 0.0, 3.0]  # joint 6 on the line of joint 1
    with pytest.raises(ConfigError, match="joints 1 and 6 lie on one line"):
        ArmGeometry.from_config(_Cfg(_table(joint_axes=axes, joint_points_m=points)))


def test_everywhere_rank_deficient_arm_is_refused():
    # six parallel vertical axes: a planar arm, rank ≤ 3 in every configuration
    axes = [[0.0, 0.0, 1.0]] * 6
    points = [[float(i), 0.0, 0.0] for i in range(6)]
    with pytest.raises(ConfigError, match="degenerate"):
        ArmGeometry.from_config(_Cfg(_table(joint_axes=axes, joint_points_m=points)))


def test_zero_axis_and_bad_shape_are_refused():
    axes = [list(a) for a in DEFAULT_ARM["joint_axes"]]
    axes[2] = [0.0, 0.0, 0.0]
    with pytest.raises(ConfigError, match=r"joint_axes\[2\]: zero axis"):
        ArmGeometry.from_config(_Cfg(_table(joint_axes=axes)))
    with pytest.raises(ConfigError, match=r"arm.joint_points_m: expected shape \(6, 3\)"):
        ArmGeometry.from_config(_Cfg(_table(joint_points_m=[[0.0, 0.0, 0.0]] * 5)))


def test_missing_table_takes_defaults(geom):
    g = ArmGeometry.from_config(_Cfg({}))
    np.testing.assert_allclose(g.forward(np.full(6, 0.3)), geom.forward(np.full(6, 0.3)), atol=0)


def test_pitch_90_degrees_is_a_singularity(geom):
    # wrist pitch joint 4 turns the vehicle about its y axis: −π/2 gives pitch +90°
    with pytest.raises(SingularityError, match="pitch near"):
        geom.forward([0, 0, 0, -math.pi / 2, 0, 0])
    with pytest.raises(SingularityError, match="Euler-angle singularity"):
        euler_zyx_from_rotation(rotation_zyx(0.3, math.pi / 2, 0.1))


def test_singular_ik_solution_is_refused(geom):
    # q5 = 90° aligns the wrist yaw axis with the wrist pitch axis (gimbal lock of the wrist)
    q = np.array([0.2, 0.3, -0.4, 0.1, math.pi / 2, 0.0])
    assert np.linalg.svd(geom.space_jacobian(q), compute_uv=False)[-1] < 1e-12
    eta = geom.forward(q)  # roll 90°: the Euler angles themselves are fine
    strict = ArmGeometry.from_config(_Cfg(_table(singular_value_min=1e-3)))
    with pytest.raises(SingularityError, match="is singular"):
        strict.inverse(eta, q0=q)


# --- helpers --------------------------------------------------------------------------------
def test_rotation_log_inverts_rodrigues():
    rng = np.random.default_rng(5)
    for angle in np.concatenate([rng.uniform(0.0, math.pi, 50), math.pi - np.logspace(-9, -2, 20),
                                 np.logspace(-12, -6, 10)]):
        w = rng.normal(size=3)
        w *= angle / np.linalg.norm(w)
        np.testing.assert_allclose(rotation_log(expm(skew(w))), w, atol=1e-9)
    # angle π exactly: any sign of the axis is a valid logarithm
    w = np.array([0.0, math.pi, 0.0])
    out = rotation_log(expm(skew(w)))
    np.testing.assert_allclose(expm(skew(out)), expm(skew(w)), atol=1e-12)
    np.testing.assert_allclose(rotation_log(np.eye(3)), 0.0, atol=0)


def test_wrap_joints_matches_encoder_range():
    q = np.array([-7.0, -math.pi, 0.0, math.pi, 4.0, 13.0])
    w = wrap_joints(q)
    assert np.all(w > -math.pi) and np.all(w <= math.pi)
    np.testing.assert_allclose(np.cos(w), np.cos(q), atol=1e-12)
    np.testing.assert_allclose(np.sin(w), np.sin(q), atol=1e-12)
