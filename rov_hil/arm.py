"""Passive 6-joint serial arm: forward kinematics, its Jacobian and numeric inverse (DESIGN §7).

The arm's base is fixed on the structure at a known earth-fixed pose; its tip holds the vehicle at a
known mount. Joint encoders therefore measure the full vehicle pose η = [x, y, z, φ, θ, ψ].

Geometry is a product of exponentials (PoE, Lynch & Park 2017, *Modern Robotics*, eq. 4.14). Every
joint is revolute, with unit axis ω_i through the point p_i, both given in the base frame at the home
configuration q = 0. With the screws moved once into the earth frame {n}, the vehicle pose is

    T_nb(q) = exp([S_1] q_1) ··· exp([S_6] q_6) · H,     H = T_n,base · M · T_b,tip⁻¹      (PoE)

where M is the tip frame in the base frame at q = 0 and T_b,tip the tip (mount) frame in the vehicle
body frame. Each exponential of a revolute screw is the rotation R_i = exp([ω_i] q_i) (Rodrigues,
Lynch & Park eq. 3.51) about the line through p_i, i.e. the translation (I − R_i) p_i.

The space Jacobian column of joint i is its current axis a_i and a point c_i on it (the home axis moved
by joints 1..i−1, Lynch & Park eq. 5.11). A point r attached to the vehicle moves with
ṙ = Σ_i a_i × (r − c_i) q̇_i and the vehicle turns with ω_n = Σ_i a_i q̇_i; the Euler rates are
Θ̇ = T_Θ Rᵀ ω_n (Fossen 2021 eq. 2.28), which gives the pose Jacobian ∂η/∂q.

The default geometry (``config/vehicles/*.toml`` ``[arm]``) is a vertical base joint, a shoulder, an
elbow and a spherical pitch-roll-yaw wrist at the mount. The two vertical joints at base and tip turn
without limits, so the yaw of the vehicle can wrap around any number of times.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from rov_hil.errors import ConfigError, SingularityError
from rov_hil.kinematics import COS_THETA_MIN, rotation_zyx, wrap_angle

N_JOINTS = 6

#: Default geometry [m, rad]: base 1 m above the NED origin level, 4.5 m to the side of the
#: scenarios' centre; 5 m upper arm (horizontal at q = 0), 5 m forearm (hanging down at q = 0).
DEFAULT_ARM = {
    "base_position_m": [-4.5, 0.0, -1.0],
    "base_euler_zyx_rad": [0.0, 0.0, 0.0],
    "joint_axes": [[0, 0, 1], [0, 1, 0], [0, 1, 0], [0, 1, 0], [1, 0, 0], [0, 0, 1]],
    "joint_points_m": [[0, 0, 0], [0, 0, 0], [5, 0, 0], [5, 0, 5], [5, 0, 5], [5, 0, 5]],
    "tip_home_position_m": [5.0, 0.0, 5.0],
    "tip_home_euler_zyx_rad": [0.0, 0.0, 0.0],
    "mount_position_m": [0.0, 0.0, -0.25],
    "mount_euler_zyx_rad": [0.0, 0.0, 0.0],
    "ik_tolerance": 1e-10,
    "ik_max_iterations": 60,
    "ik_max_step_rad": 0.5,
    "singular_value_min": 1e-6,
}


# --- pure helpers ---------------------------------------------------------------------------
def euler_zyx_from_rotation(R: np.ndarray) -> np.ndarray:
    """zyx Euler angles (φ, θ, ψ) of a rotation matrix R^n_b, inverse of Fossen 2021 eq. 2.18.

    φ = atan2(R32, R33), θ = −asin(R31), ψ = atan2(R21, R11).

    Raises
    ------
    SingularityError
        If |cos θ| < :data:`rov_hil.kinematics.COS_THETA_MIN` (pitch at ±90°, yaw and roll not
        separable).
    """
    s_th = -float(R[2, 0])
    c_th = math.hypot(float(R[2, 1]), float(R[2, 2]))
    if c_th < COS_THETA_MIN:
        raise SingularityError(
            f"Euler-angle singularity: |cos(theta)| = {c_th:.3g} < {COS_THETA_MIN} (pitch near ±90°)"
        )
    return np.array(
        [
            math.atan2(float(R[2, 1]), float(R[2, 2])),
            math.atan2(s_th, c_th),
            math.atan2(float(R[1, 0]), float(R[0, 0])),
        ]
    )


def rotation_log(R: np.ndarray) -> np.ndarray:
    """Rotation vector w with exp([w]) = R (matrix logarithm on SO(3), Lynch & Park eq. 3.58-3.61).

    The angle is atan2(‖vee(R − Rᵀ)‖/2, (tr R − 1)/2), accurate near 0 and near π alike; near π the
    axis comes from the symmetric part, (R + Rᵀ)/2 = cos α I + (1 − cos α) a aᵀ.
    """
    vee = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    s = 0.5 * float(np.linalg.norm(vee))
    c = 0.5 * (float(np.trace(R)) - 1.0)
    angle = math.atan2(s, c)
    if angle < 1e-7:
        return 0.5 * vee  # first order: R ≈ I + [w]
    if math.pi - angle < 1e-3:
        aat = (0.5 * (R + R.T) - c * np.eye(3)) / (1.0 - c)
        k = int(np.argmax(np.diag(aat)))
        axis = aat[:, k] / math.sqrt(aat[k, k])
        if float(axis @ vee) < 0.0:  # the skew part (∝ sin α · a) fixes the sign
            axis = -axis
        return angle * axis
    return angle / (2.0 * s) * vee


# --- geometry -------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class ArmGeometry:
    """Calibrated geometry of the passive arm (PoE model, see the module docstring).

    Attributes
    ----------
    base_rotation, base_position : (3, 3), (3,)
        Pose of the base frame in NED [-, m].
    axes, points : (6, 3)
        Unit joint axes ω_i [-] and one point p_i on each axis [m], base frame, q = 0.
    tip_home_rotation, tip_home_position : (3, 3), (3,)
        M, the tip frame in the base frame at q = 0 [-, m].
    mount_rotation, mount_position : (3, 3), (3,)
        T_b,tip, the tip frame in the vehicle body frame [-, m].
    ik_tolerance : float
        [m, rad] IK stops when both the position and the rotation error norms are below this.
    ik_max_iterations : int
        [-] Newton iterations before IK gives up.
    ik_max_step_rad : float
        [rad] largest joint step per IK iteration (trust region).
    singular_value_min : float
        [m/rad] smallest singular value of the space Jacobian accepted as non-singular.
    """

    base_rotation: np.ndarray
    base_position: np.ndarray
    axes: np.ndarray
    points: np.ndarray
    tip_home_rotation: np.ndarray
    tip_home_position: np.ndarray
    mount_rotation: np.ndarray
    mount_position: np.ndarray
    ik_tolerance: float = 1e-10
    ik_max_iterations: int = 60
    ik_max_step_rad: float = 0.5
    singular_value_min: float = 1e-6
    # derived, earth frame (filled in __post_init__)
    axes_n: np.ndarray = field(init=False, repr=False)
    points_n: np.ndarray = field(init=False, repr=False)
    home_rotation: np.ndarray = field(init=False, repr=False)
    home_position: np.ndarray = field(init=False, repr=False)
    _axes_list: tuple = field(init=False, repr=False)
    _points_list: tuple = field(init=False, repr=False)
    _home_list: tuple = field(init=False, repr=False)

    def __post_init__(self):
        axes = np.asarray(self.axes, dtype=float)
        points = np.asarray(self.points, dtype=float)
        if axes.shape != (N_JOINTS, 3) or points.shape != (N_JOINTS, 3):
            raise ConfigError(
                f"arm.joint_axes / arm.joint_points_m: expected shape (6, 3), got {axes.shape} and {points.shape}"
            )
        norms = np.linalg.norm(axes, axis=1)
        for i, n in enumerate(norms):
            if not n > 1e-9:
                raise ConfigError(f"arm.joint_axes[{i}]: zero axis {axes[i].tolist()}")
        axes = axes / norms[:, None]
        Rb, pb = np.asarray(self.base_rotation, float), np.asarray(self.base_position, float)
        axes_n = axes @ Rb.T
        points_n = points @ Rb.T + pb
        # H = T_n,base · M · T_b,tip⁻¹ : the vehicle pose at q = 0
        R_tip = Rb @ np.asarray(self.tip_home_rotation, float)
        p_tip = Rb @ np.asarray(self.tip_home_position, float) + pb
        Rm, pm = np.asarray(self.mount_rotation, float), np.asarray(self.mount_position, float)
        home_R = R_tip @ Rm.T
        home_p = p_tip - home_R @ pm
        for name, value in (("axes", axes), ("axes_n", axes_n), ("points_n", points_n), ("home_rotation", home_R),
                            ("home_position", home_p), ("_axes_list", tuple(map(tuple, axes_n.tolist()))),
                            ("_points_list", tuple(map(tuple, points_n.tolist()))),
                            ("_home_list", (tuple(map(tuple, home_R.tolist())), tuple(home_p.tolist())))):
            object.__setattr__(self, name, value)
        _check_degenerate(self)

    # --- construction ---------------------------------------------------------------------
    @classmethod
    def from_config(cls, vehicle_config=None) -> "ArmGeometry":
        """Build from the ``[arm]`` table of a :class:`rov_hil.config.VehicleConfig`.

        Missing keys (or a missing table) take the values of :data:`DEFAULT_ARM`.
        """
        if vehicle_config is None:
            from rov_hil.config import Section

            sec = Section({}, "arm", "defaults")
        else:
            sec = vehicle_config.section("arm", required=False)
        d = DEFAULT_ARM
        return cls(
            base_rotation=rotation_zyx(*sec.array("base_euler_zyx_rad", (3,), d["base_euler_zyx_rad"])),
            base_position=sec.array("base_position_m", (3,), d["base_position_m"]),
            axes=sec.array("joint_axes", (N_JOINTS, 3), d["joint_axes"]),
            points=sec.array("joint_points_m", (N_JOINTS, 3), d["joint_points_m"]),
            tip_home_rotation=rotation_zyx(*sec.array("tip_home_euler_zyx_rad", (3,), d["tip_home_euler_zyx_rad"])),
            tip_home_position=sec.array("tip_home_position_m", (3,), d["tip_home_position_m"]),
            mount_rotation=rotation_zyx(*sec.array("mount_euler_zyx_rad", (3,), d["mount_euler_zyx_rad"])),
            mount_position=sec.array("mount_position_m", (3,), d["mount_position_m"]),
            ik_tolerance=sec.number("ik_tolerance", d["ik_tolerance"], lo=0.0, strict_lo=True),
            ik_max_iterations=int(sec.number("ik_max_iterations", d["ik_max_iterations"], lo=1.0)),
            ik_max_step_rad=sec.number("ik_max_step_rad", d["ik_max_step_rad"], lo=0.0, strict_lo=True),
            singular_value_min=sec.number("singular_value_min", d["singular_value_min"], lo=0.0, strict_lo=True),
        )

    # --- kinematics -----------------------------------------------------------------------
    def transform(self, q) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Vehicle pose and current joint lines for joint angles q (eq. PoE).

        Returns
        -------
        R_nb : (3, 3)
            Vehicle attitude.
        p_n : (3,)
            Vehicle origin CO in NED [m].
        a : (6, 3)
            Current joint axes in NED.
        c : (6, 3)
            One point on each current joint axis [m].
        """
        R, p, a, c = self._chain(q)
        return R, p, np.array(a), np.array(c)

    def _chain(self, q):
        q = np.asarray(q, dtype=float)
        if q.shape != (N_JOINTS,):
            raise ValueError(f"arm joints: expected 6 angles, got shape {q.shape}")
        R, p, a, c = _poe_chain(self._axes_list, self._points_list, q.tolist())
        R = np.array(R).reshape(3, 3)
        return R @ self.home_rotation, R @ self.home_position + p, a, c

    def _pose_scalar(self, q) -> list[float]:
        """η(q) as six floats: the chain, the home transform H and the Euler angles in scalar code."""
        q = np.asarray(q, dtype=float)
        if q.shape != (N_JOINTS,):
            raise ValueError(f"arm joints: expected 6 angles, got shape {q.shape}")
        (r00, r01, r02, r10, r11, r12, r20, r21, r22), (t0, t1, t2), _, _ = _poe_chain(
            self._axes_list, self._points_list, q.tolist())
        (h00, h01, h02), (h10, h11, h12), (h20, h21, h22) = self._home_list[0]
        hx, hy, hz = self._home_list[1]
        # R_v = R H_R (only the rows/columns the Euler angles need), p_v = R H_p + t
        v00 = r00 * h00 + r01 * h10 + r02 * h20
        v10 = r10 * h00 + r11 * h10 + r12 * h20
        v20 = r20 * h00 + r21 * h10 + r22 * h20
        v21 = r20 * h01 + r21 * h11 + r22 * h21
        v22 = r20 * h02 + r21 * h12 + r22 * h22
        c_th = math.hypot(v21, v22)
        if c_th < COS_THETA_MIN:
            raise SingularityError(
                f"Euler-angle singularity: |cos(theta)| = {c_th:.3g} < {COS_THETA_MIN} (pitch near ±90°)"
            )
        return [
            r00 * hx + r01 * hy + r02 * hz + t0,
            r10 * hx + r11 * hy + r12 * hz + t1,
            r20 * hx + r21 * hy + r22 * hz + t2,
            math.atan2(v21, v22),
            math.atan2(-v20, c_th),
            math.atan2(v10, v00),
        ]

    def space_jacobian(self, q) -> np.ndarray:
        """Geometric Jacobian [ṗ_CO; ω_n] = J_s q̇ (6×6), earth frame, at the vehicle origin CO."""
        _, p, a, c = self._chain(q)
        return _space_jacobian(p, a, c)

    def forward(self, q) -> np.ndarray:
        """Forward kinematics q → η = [x, y, z, φ, θ, ψ] (NED, zyx Euler, angles in (−π, π]).

        Raises
        ------
        SingularityError
            If the pose has pitch at ±90° (Euler angles undefined).
        """
        return np.array(self._pose_scalar(q))

    def forward_with_jacobian(self, q) -> tuple[np.ndarray, np.ndarray]:
        """η(q) and the pose Jacobian ∂η/∂q (6×6) in one pass (scalar code).

        ∂η/∂q = [[J_lin], [T_Θ(φ, θ) Rᵀ J_ang]] (module docstring; Fossen 2021 eq. 2.28).
        """
        q = np.asarray(q, dtype=float)
        if q.shape != (N_JOINTS,):
            raise ValueError(f"arm joints: expected 6 angles, got shape {q.shape}")
        (r00, r01, r02, r10, r11, r12, r20, r21, r22), (t0, t1, t2), a, c = _poe_chain(
            self._axes_list, self._points_list, q.tolist())
        (h00, h01, h02), (h10, h11, h12), (h20, h21, h22) = self._home_list[0]
        hx, hy, hz = self._home_list[1]
        # R_v = R H_R, p_v = R H_p + t
        v00 = r00 * h00 + r01 * h10 + r02 * h20
        v01 = r00 * h01 + r01 * h11 + r02 * h21
        v02 = r00 * h02 + r01 * h12 + r02 * h22
        v10 = r10 * h00 + r11 * h10 + r12 * h20
        v11 = r10 * h01 + r11 * h11 + r12 * h21
        v12 = r10 * h02 + r11 * h12 + r12 * h22
        v20 = r20 * h00 + r21 * h10 + r22 * h20
        v21 = r20 * h01 + r21 * h11 + r22 * h21
        v22 = r20 * h02 + r21 * h12 + r22 * h22
        px = r00 * hx + r01 * hy + r02 * hz + t0
        py = r10 * hx + r11 * hy + r12 * hz + t1
        pz = r20 * hx + r21 * hy + r22 * hz + t2
        c_th = math.hypot(v21, v22)
        if c_th < COS_THETA_MIN:
            raise SingularityError(
                f"Euler-angle singularity: |cos(theta)| = {c_th:.3g} < {COS_THETA_MIN} (pitch near ±90°)"
            )
        phi, theta = math.atan2(v21, v22), math.atan2(-v20, c_th)
        eta = [px, py, pz, phi, theta, math.atan2(v10, v00)]
        # M = T_Θ Rᵀ, T_Θ = [[1, sφ tθ, cφ tθ], [0, cφ, −sφ], [0, sφ/cθ, cφ/cθ]]
        sf, cf = math.sin(phi), math.cos(phi)
        ct = math.cos(theta)
        tt = math.sin(theta) / ct
        T1, T2 = (sf * tt, cf * tt), (sf / ct, cf / ct)
        m0 = (v00 + T1[0] * v01 + T1[1] * v02, v10 + T1[0] * v11 + T1[1] * v12, v20 + T1[0] * v21 + T1[1] * v22)
        m1 = (cf * v01 - sf * v02, cf * v11 - sf * v12, cf * v21 - sf * v22)
        m2 = (T2[0] * v01 + T2[1] * v02, T2[0] * v11 + T2[1] * v12, T2[0] * v21 + T2[1] * v22)
        cols = []
        for (a0, a1, a2), (c0, c1, c2) in zip(a, c):
            d0, d1, d2 = px - c0, py - c1, pz - c2
            cols.append((a1 * d2 - a2 * d1, a2 * d0 - a0 * d2, a0 * d1 - a1 * d0,
                         m0[0] * a0 + m0[1] * a1 + m0[2] * a2, m1[0] * a0 + m1[1] * a1 + m1[2] * a2,
                         m2[0] * a0 + m2[1] * a1 + m2[2] * a2))
        return np.array(eta), np.array(cols).T

    def pose_jacobian(self, q) -> np.ndarray:
        """∂η/∂q, see :meth:`forward_with_jacobian`."""
        return self.forward_with_jacobian(q)[1]

    def inverse(self, eta, q0=None) -> np.ndarray:
        """Numeric inverse kinematics η → q, Newton steps with Levenberg-Marquardt damping.

        Iterates Δq = (JᵀJ + μI)⁻¹ Jᵀ e with the space Jacobian J, the pose error
        e = [p* − p; log(R* Rᵀ)] and μ = ‖e‖² (vanishing damping keeps quadratic convergence),
        each step limited to ``ik_max_step_rad``.

        Parameters
        ----------
        eta : (6,)
            Target vehicle pose.
        q0 : (6,), optional
            Warm start (the previous solution); default the home configuration q = 0.

        Returns
        -------
        q : (6,)
            Joint angles (not wrapped; continuous with ``q0``).

        Raises
        ------
        SingularityError
            If IK does not converge (pose outside the workspace) or ends at a singular configuration.
        """
        eta = np.asarray(eta, dtype=float)
        R_t = rotation_zyx(eta[3], eta[4], eta[5])
        p_t = eta[:3]
        q = np.zeros(N_JOINTS) if q0 is None else np.array(q0, dtype=float)
        tol = self.ik_tolerance
        for _ in range(self.ik_max_iterations):
            R, p, a, c = self._chain(q)
            e = np.concatenate([p_t - p, rotation_log(R_t @ R.T)])
            el = e.tolist()
            e_pos = math.sqrt(el[0] ** 2 + el[1] ** 2 + el[2] ** 2)
            e_rot = math.sqrt(el[3] ** 2 + el[4] ** 2 + el[5] ** 2)
            J = _space_jacobian(p, a, c)
            if e_pos < tol and e_rot < tol:
                smin = float(np.linalg.svd(J, compute_uv=False)[-1])
                if smin < self.singular_value_min:
                    raise SingularityError(
                        f"arm IK: solution q = {np.round(q, 6).tolist()} is singular "
                        f"(smallest singular value {smin:.3g} < singular_value_min {self.singular_value_min})"
                    )
                return q
            mu = e_pos * e_pos + e_rot * e_rot
            JT = J.T
            A = JT @ J
            A.flat[:: N_JOINTS + 1] += mu
            dq = np.linalg.solve(A, JT @ e)
            step = float(np.max(np.abs(dq)))
            if step > self.ik_max_step_rad:
                dq *= self.ik_max_step_rad / step
            q = q + dq
        e_norm = math.hypot(e_pos, e_rot)
        raise SingularityError(
            f"arm IK did not converge for eta = {np.round(eta, 6).tolist()} in {self.ik_max_iterations} iterations "
            f"(last error {e_norm:.3g}); the pose is outside the workspace or at a singular configuration"
        )


def _poe_chain(axes, points, q):
    """Product of the six joint exponentials and the current joint lines (eq. PoE).

    Scalar code on Python floats: for six 3×3 factors it is about three times faster than numpy,
    whose per-call overhead dominates at this size.

    Returns the accumulated rotation (row-major, 9 floats), translation (3), and for each joint i its
    axis a_i = R_{1..i−1} ω_i and a point c_i = T_{1..i−1} p_i.
    """
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
    t0 = t1 = t2 = 0.0
    a_out, c_out = [], []
    for (wx, wy, wz), (px, py, pz), qi in zip(axes, points, q):
        a_out.append((r00 * wx + r01 * wy + r02 * wz, r10 * wx + r11 * wy + r12 * wz, r20 * wx + r21 * wy + r22 * wz))
        c_out.append((r00 * px + r01 * py + r02 * pz + t0, r10 * px + r11 * py + r12 * pz + t1,
                      r20 * px + r21 * py + r22 * pz + t2))
        s, v = math.sin(qi), 1.0 - math.cos(qi)
        # E = I + s[ω] + (1 − cos q)[ω]²  (Rodrigues, L&P eq. 3.51)
        e00, e01, e02 = 1.0 - v * (wy * wy + wz * wz), -s * wz + v * wx * wy, s * wy + v * wx * wz
        e10, e11, e12 = s * wz + v * wx * wy, 1.0 - v * (wx * wx + wz * wz), -s * wx + v * wy * wz
        e20, e21, e22 = -s * wy + v * wx * wz, s * wx + v * wy * wz, 1.0 - v * (wx * wx + wy * wy)
        # translation of the screw: (I − E) p
        f0 = px - (e00 * px + e01 * py + e02 * pz)
        f1 = py - (e10 * px + e11 * py + e12 * pz)
        f2 = pz - (e20 * px + e21 * py + e22 * pz)
        t0, t1, t2 = (r00 * f0 + r01 * f1 + r02 * f2 + t0, r10 * f0 + r11 * f1 + r12 * f2 + t1,
                      r20 * f0 + r21 * f1 + r22 * f2 + t2)
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = (
            r00 * e00 + r01 * e10 + r02 * e20, r00 * e01 + r01 * e11 + r02 * e21, r00 * e02 + r01 * e12 + r02 * e22,
            r10 * e00 + r11 * e10 + r12 * e20, r10 * e01 + r11 * e11 + r12 * e21, r10 * e02 + r11 * e12 + r12 * e22,
            r20 * e00 + r21 * e10 + r22 * e20, r20 * e01 + r21 * e11 + r22 * e21, r20 * e02 + r21 * e12 + r22 * e22,
        )
    return (r00, r01, r02, r10, r11, r12, r20, r21, r22), (t0, t1, t2), a_out, c_out


def _space_jacobian(p, a, c) -> np.ndarray:
    """[ṗ; ω] columns: ṗ = Σ a_i × (p − c_i) q̇_i, ω = Σ a_i q̇_i (L&P eq. 5.11, at the point p)."""
    p0, p1, p2 = float(p[0]), float(p[1]), float(p[2])
    cols = []
    for (a0, a1, a2), (c0, c1, c2) in zip(a, c):
        d0, d1, d2 = p0 - c0, p1 - c1, p2 - c2
        cols.append((a1 * d2 - a2 * d1, a2 * d0 - a0 * d2, a0 * d1 - a1 * d0, a0, a1, a2))
    return np.array(cols).T.copy()


def _check_degenerate(geom: ArmGeometry) -> None:
    """Refuse geometry whose Jacobian is rank-deficient everywhere (e.g. two joints on one line)."""
    for i in range(N_JOINTS):
        for j in range(i + 1, N_JOINTS):
            ai, aj = geom.axes_n[i], geom.axes_n[j]
            if abs(abs(float(ai @ aj)) - 1.0) < 1e-12:
                d = geom.points_n[j] - geom.points_n[i]
                if np.linalg.norm(np.cross(ai, d)) < 1e-9:
                    raise ConfigError(
                        f"arm.joint_axes / arm.joint_points_m: joints {i + 1} and {j + 1} lie on one line "
                        f"(axis {geom.axes[i].tolist()} through {geom.points[i].tolist()}); the arm has < 6 DOF"
                    )
    rng = np.random.default_rng(12345)  # fixed probe configurations: the check is deterministic
    best = 0.0
    for _ in range(8):
        q = rng.uniform(-math.pi, math.pi, N_JOINTS)
        s = np.linalg.svd(geom.space_jacobian(q), compute_uv=False)
        best = max(best, float(s[-1] / s[0]))
    if best < 1e-9:
        raise ConfigError(
            "arm.joint_axes / arm.joint_points_m: geometry is degenerate, the Jacobian is rank-deficient "
            f"at every probed configuration (best σ_min/σ_max = {best:.3g})"
        )


class ArmIK:
    """Warm-started inverse kinematics for the simulator.

    Each solve starts from the linear extrapolation 2 q_k − q_{k−1} of the last two solutions (the
    simulator samples the arm on a uniform grid, so this is a first-order prediction of the next
    solution and saves about one Newton iteration), or from the last solution after a reset.

    Parameters
    ----------
    geometry : ArmGeometry
    q0 : (6,), optional
        First warm start; default the home configuration.
    """

    def __init__(self, geometry: ArmGeometry, q0=None):
        self.geometry = geometry
        self._initial = np.zeros(N_JOINTS) if q0 is None else np.array(q0, dtype=float)
        self.q = self._initial.copy()
        self._previous: np.ndarray | None = None

    def solve(self, eta) -> np.ndarray:
        """Joint angles for pose η, continuous with the previous solution (not wrapped)."""
        start = self.q if self._previous is None else 2.0 * self.q - self._previous
        try:
            q = self.geometry.inverse(eta, start)
        except SingularityError:
            if self._previous is None:
                raise
            q = self.geometry.inverse(eta, self.q)  # the prediction overshot: plain warm start
        self._previous, self.q = self.q, q
        return q.copy()

    def reset(self) -> None:
        """Restore the initial warm start."""
        self.q = self._initial.copy()
        self._previous = None


def wrap_joints(q) -> np.ndarray:
    """Joint angles wrapped to (−π, π], as an absolute encoder reports them."""
    return np.asarray(wrap_angle(np.asarray(q, dtype=float)), dtype=float)
