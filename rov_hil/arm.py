"""Passive 6-joint serial arm: forward kinematics, its Jacobian and numeric inverse.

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

Where numba imports, FK, IK and the σ_min bound run compiled (:mod:`rov_hil.arm_kernels`, the same
formulas); the float code here is their oracle and their fallback.
"""

from __future__ import annotations

import math
from typing import Any
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg.lapack import dgetrf, dposv

from rov_hil.errors import ConfigError, SingularityError
from rov_hil.jit import kernels
from rov_hil.kinematics import COS_THETA_MIN, rotation_zyx, wrap_angle

N_JOINTS = 6

#: Default geometry [m, rad]: base 1 m above the NED origin level, 4.5 m to the side of the
#: scenarios' centre; 5 m upper arm (horizontal at q = 0), 5 m forearm (hanging down at q = 0).
DEFAULT_ARM: dict[str, Any] = {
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
def _load_kernels():
    """The compiled kernels of this module (:mod:`rov_hil.arm_kernels`), imported when first built (numba)."""
    from rov_hil import arm_kernels  # noqa: PLC0415

    return arm_kernels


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
    _home_list: tuple = field(init=False, repr=False)
    _screws: tuple = field(init=False, repr=False)
    _ik: Any = field(init=False, repr=False)  # the compiled IK and its constants, or None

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
                            ("home_position", home_p),
                            ("_home_list", (tuple(map(tuple, home_R.tolist())), tuple(home_p.tolist()))),
                            ("_screws", _screw_constants(axes_n, points_n))):
            object.__setattr__(self, name, value)
        k = kernels(_load_kernels)
        object.__setattr__(self, "_ik", None if k is None else (
            k.ik_solve, k.pack_screws(self._screws), k.pack_home(self._home_list), k.fk_pose,
            k.sigma_min_lower_bound))
        if k is not None:  # numba loads a kernel on its first call: here, not on a tick
            solve, screws, home, fk, bound = self._ik
            fk(screws, home, np.zeros(N_JOINTS), False)
            eta, _, _ = fk(screws, home, np.zeros(N_JOINTS), True)
            _, _, _, Jt, _, _ = solve(screws, home, np.array(eta.tolist()), np.zeros(N_JOINTS),
                                      float(self.ik_tolerance), float(self.ik_max_step_rad), int(self.ik_max_iterations))
            bound(Jt)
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
        geometry = cls(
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
        sec.check_keys()
        return geometry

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
        R, p, a, c = _poe_chain(self._screws, _joint_list(q))
        R = np.array(R).reshape(3, 3)
        return R @ self.home_rotation, R @ self.home_position + p, a, c

    def _pose_scalar(self, q) -> list[float]:
        """η(q) as six floats: the chain, the home transform H and the Euler angles in scalar code."""
        (r00, r01, r02, r10, r11, r12, r20, r21, r22), (t0, t1, t2), _, _ = _poe_chain(
            self._screws, _joint_list(q), lines=False)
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
        if self._ik is not None:
            return self._forward_compiled(q, False)[0]
        return np.array(self._pose_scalar(q))

    def _forward_compiled(self, q, with_jacobian: bool) -> tuple[np.ndarray, np.ndarray]:
        """η(q) (and ∂η/∂q) by :func:`rov_hil.arm_kernels.fk_pose`; the same refusal at θ = ±90°."""
        _, screws, home, fk, _ = self._ik
        eta, J, c_th = fk(screws, home, np.array(_joint_list(q)), with_jacobian)
        if c_th < COS_THETA_MIN:
            raise SingularityError(
                f"Euler-angle singularity: |cos(theta)| = {c_th:.3g} < {COS_THETA_MIN} (pitch near ±90°)"
            )
        return eta, J

    def forward_with_jacobian(self, q) -> tuple[np.ndarray, np.ndarray]:
        """η(q) and the pose Jacobian ∂η/∂q (6×6) in one pass (scalar code).

        ∂η/∂q = [[J_lin], [T_Θ(φ, θ) Rᵀ J_ang]] (module docstring; Fossen 2021 eq. 2.28).
        """
        if self._ik is not None:
            return self._forward_compiled(q, True)
        (r00, r01, r02, r10, r11, r12, r20, r21, r22), (t0, t1, t2), a, c = _poe_chain(
            self._screws, _joint_list(q))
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
        each step limited to ``ik_max_step_rad`` (implementation notes: :meth:`solve_counted`).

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
        return self.solve_counted(eta, q0)[0]

    def solve_counted(self, eta, q0=None) -> tuple[np.ndarray, int]:
        """:meth:`inverse` and the number of Newton steps it took.

        An iteration works on Python floats (at 3×3 numpy's per-call overhead dominates), with one
        LAPACK call for the 6×6 step:

        * chain and pose from :func:`_poe_chain` (eq. PoE), p = R H_p + t;
        * rotation error log(R* Rᵀ) = log(G R_cᵀ) with G = R* H_Rᵀ formed once per solve
          (R = R_c H_R, R_c the product of the joint exponentials);
        * J columns [a_i × (p − c_i); a_i] (L&P eq. 5.11), then (JᵀJ + μI) Δq = Jᵀe by LAPACK's
          Cholesky solver (``dposv``, without the checks of ``numpy.linalg.solve``);
        * at convergence the singularity test σ_min(J) ≥ ``singular_value_min`` is first tried with
          the bound of :func:`_sigma_min_lower_bound` (no SVD when it already decides), else the SVD.
        """
        e6 = np.asarray(eta, dtype=float)
        if e6.shape != (N_JOINTS,):
            raise ValueError(f"arm IK target: expected a pose of 6 values, got shape {e6.shape}")
        if self._ik is not None:  # the same iterations compiled (rov_hil.arm_kernels.ik_solve)
            return self._solve_compiled(e6, q0)
        px_t, py_t, pz_t, phi, theta, psi = e6.tolist()
        q = [0.0] * N_JOINTS if q0 is None else _joint_list(q0)  # rebound each step, never mutated
        # R* (Fossen 2021 eq. 2.18) and G = R* H_Rᵀ
        cf, sf, ct, st = math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta)
        cp, sp = math.cos(psi), math.sin(psi)
        Rt = ((cp * ct, -sp * cf + cp * st * sf, sp * sf + cp * cf * st),
              (sp * ct, cp * cf + sf * st * sp, -cp * sf + st * sp * cf),
              (-st, ct * sf, ct * cf))
        H, (hx, hy, hz) = self._home_list
        G = [[Rt[i][0] * H[j][0] + Rt[i][1] * H[j][1] + Rt[i][2] * H[j][2] for j in range(3)] for i in range(3)]
        (g00, g01, g02), (g10, g11, g12), (g20, g21, g22) = G
        screws = self._screws
        tol, max_step = self.ik_tolerance, self.ik_max_step_rad
        for it in range(self.ik_max_iterations):
            (r00, r01, r02, r10, r11, r12, r20, r21, r22), (t0, t1, t2), a, c = _poe_chain(screws, q)
            px = r00 * hx + r01 * hy + r02 * hz + t0
            py = r10 * hx + r11 * hy + r12 * hz + t1
            pz = r20 * hx + r21 * hy + r22 * hz + t2
            # M = R* Rᵀ = G R_cᵀ; only the skew part and the trace enter the logarithm
            m00 = g00 * r00 + g01 * r01 + g02 * r02
            m11 = g10 * r10 + g11 * r11 + g12 * r12
            m22 = g20 * r20 + g21 * r21 + g22 * r22
            m01 = g00 * r10 + g01 * r11 + g02 * r12
            m10 = g10 * r00 + g11 * r01 + g12 * r02
            m02 = g00 * r20 + g01 * r21 + g02 * r22
            m20 = g20 * r00 + g21 * r01 + g22 * r02
            m12 = g10 * r20 + g11 * r21 + g12 * r22
            m21 = g20 * r10 + g21 * r11 + g22 * r12
            wx, wy, wz = _log_from_parts(m21 - m12, m02 - m20, m10 - m01, m00 + m11 + m22,
                                         (m00, m01, m02, m10, m11, m12, m20, m21, m22))
            e = (px_t - px, py_t - py, pz_t - pz, wx, wy, wz)
            e_pos = math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
            e_rot = math.sqrt(wx * wx + wy * wy + wz * wz)
            J = []  # columns [a_i × (p − c_i); a_i]
            for (a0, a1, a2), (c0, c1, c2) in zip(a, c):
                d0, d1, d2 = px - c0, py - c1, pz - c2
                J.append((a1 * d2 - a2 * d1, a2 * d0 - a0 * d2, a0 * d1 - a1 * d0, a0, a1, a2))
            Jt = np.array(J)  # Jᵀ: its rows are the columns of J
            if e_pos < tol and e_rot < tol:
                self._check_singular(Jt, q)
                return np.array(q), it
            mu = e_pos * e_pos + e_rot * e_rot
            A = Jt @ Jt.T  # JᵀJ + μI
            A.flat[:: N_JOINTS + 1] += mu
            b = Jt @ e
            _, dq, info = dposv(A, b, lower=1)  # Cholesky solve (A is symmetric positive definite)
            if info != 0:  # numerically indefinite (μ underflowed at a singular J): LU instead
                dq = np.linalg.solve(A, b)
            dq = dq.tolist()
            step = max(abs(d) for d in dq)
            k = max_step / step if step > max_step else 1.0
            q = [qi + k * d for qi, d in zip(q, dq)]
        e_norm = math.hypot(e_pos, e_rot)
        raise SingularityError(
            f"arm IK did not converge for eta = {np.round(e6, 6).tolist()} in {self.ik_max_iterations} iterations "
            f"(last error {e_norm:.3g}); the pose is outside the workspace or at a singular configuration"
        )

    def _solve_compiled(self, e6: np.ndarray, q0) -> tuple[np.ndarray, int]:
        """:meth:`solve_counted` through :func:`rov_hil.arm_kernels.ik_solve`; the same checks and errors."""
        solve, screws, home, _, bound = self._ik
        start = np.zeros(N_JOINTS) if q0 is None else np.array(_joint_list(q0))
        q, it, converged, Jt, e_pos, e_rot = solve(screws, home, e6, start, float(self.ik_tolerance),
                                                   float(self.ik_max_step_rad), int(self.ik_max_iterations))
        if not converged:
            raise SingularityError(
                f"arm IK did not converge for eta = {np.round(e6, 6).tolist()} in {self.ik_max_iterations} "
                f"iterations (last error {math.hypot(e_pos, e_rot):.3g}); the pose is outside the workspace or "
                "at a singular configuration"
            )
        if bound(Jt) < self.singular_value_min:  # the bound of _sigma_min_lower_bound, compiled
            self._check_singular(Jt, q.tolist(), bounded=True)
        return q, it

    def _check_singular(self, Jt: np.ndarray, q, bounded: bool = False) -> None:
        """Raise SingularityError when σ_min(J) < ``singular_value_min`` (Jt = Jᵀ, same σ);
        ``bounded``: the lower bound was tried already and did not decide."""
        if not bounded and _sigma_min_lower_bound(Jt) >= self.singular_value_min:
            return
        smin = float(np.linalg.svd(Jt, compute_uv=False)[-1])
        if smin < self.singular_value_min:
            raise SingularityError(
                f"arm IK: solution q = {np.round(q, 6).tolist()} is singular "
                f"(smallest singular value {smin:.3g} < singular_value_min {self.singular_value_min})"
            )


def _joint_list(q) -> list[float]:
    """Six joint angles as a list of Python floats (such a list passes through), else ValueError."""
    if type(q) is list and len(q) == N_JOINTS and all(type(v) is float for v in q):
        return q
    q = np.asarray(q, dtype=float)
    if q.shape != (N_JOINTS,):
        raise ValueError(f"arm joints: expected 6 angles, got shape {q.shape}")
    return q.tolist()


def _screw_constants(axes_n: np.ndarray, points_n: np.ndarray) -> tuple:
    """Per joint, the constants of its exponential (see :func:`_poe_chain`), as Python floats:
    ω, p, the entries of ωωᵀ − I = [ω]² (unit ω), ω × p and ω × (ω × p)."""
    out = []
    for w, p in zip(axes_n.tolist(), points_n.tolist()):
        wx, wy, wz = w
        k1 = np.cross(w, p)
        k2 = np.cross(w, k1)
        out.append((wx, wy, wz, *p, wx * wx - 1.0, wy * wy - 1.0, wz * wz - 1.0, wx * wy, wx * wz, wy * wz,
                    *k1.tolist(), *k2.tolist()))
    return tuple(out)


def _poe_chain(screws, q, lines: bool = True):
    """Product of the six joint exponentials and the current joint lines (eq. PoE).

    Scalar code on Python floats: for six 3×3 factors it is about three times faster than numpy,
    whose per-call overhead dominates at this size. With s = sin q_i, v = 1 − cos q_i, each factor is

        E_i = I + s [ω_i] + v [ω_i]²                        (Rodrigues, L&P eq. 3.51)
        (I − E_i) p_i = −s ω_i × p_i − v ω_i × (ω_i × p_i)   (translation of the screw)

    with the constants of :func:`_screw_constants`.

    Returns the accumulated rotation (row-major, 9 floats), translation (3), and, when ``lines``,
    for each joint i its axis a_i = R_{1..i−1} ω_i and a point c_i = T_{1..i−1} p_i (else None).
    """
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
    t0 = t1 = t2 = 0.0
    a_out: list = []
    c_out: list = []
    for (wx, wy, wz, px, py, pz, xx, yy, zz, xy, xz, yz, k10, k11, k12, k20, k21, k22), qi in zip(screws, q):
        if lines:
            a_out.append((r00 * wx + r01 * wy + r02 * wz, r10 * wx + r11 * wy + r12 * wz,
                          r20 * wx + r21 * wy + r22 * wz))
            c_out.append((r00 * px + r01 * py + r02 * pz + t0, r10 * px + r11 * py + r12 * pz + t1,
                          r20 * px + r21 * py + r22 * pz + t2))
        s, v = math.sin(qi), 1.0 - math.cos(qi)
        sx, sy, sz = s * wx, s * wy, s * wz
        e00, e01, e02 = 1.0 + v * xx, v * xy - sz, v * xz + sy
        e10, e11, e12 = v * xy + sz, 1.0 + v * yy, v * yz - sx
        e20, e21, e22 = v * xz - sy, v * yz + sx, 1.0 + v * zz
        f0, f1, f2 = -s * k10 - v * k20, -s * k11 - v * k21, -s * k12 - v * k22
        t0, t1, t2 = (r00 * f0 + r01 * f1 + r02 * f2 + t0, r10 * f0 + r11 * f1 + r12 * f2 + t1,
                      r20 * f0 + r21 * f1 + r22 * f2 + t2)
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = (
            r00 * e00 + r01 * e10 + r02 * e20, r00 * e01 + r01 * e11 + r02 * e21, r00 * e02 + r01 * e12 + r02 * e22,
            r10 * e00 + r11 * e10 + r12 * e20, r10 * e01 + r11 * e11 + r12 * e21, r10 * e02 + r11 * e12 + r12 * e22,
            r20 * e00 + r21 * e10 + r22 * e20, r20 * e01 + r21 * e11 + r22 * e21, r20 * e02 + r21 * e12 + r22 * e22,
        )
    return (r00, r01, r02, r10, r11, r12, r20, r21, r22), (t0, t1, t2), (a_out if lines else None), \
        (c_out if lines else None)


def _space_jacobian(p, a, c) -> np.ndarray:
    """[ṗ; ω] columns: ṗ = Σ a_i × (p − c_i) q̇_i, ω = Σ a_i q̇_i (L&P eq. 5.11, at the point p)."""
    p0, p1, p2 = float(p[0]), float(p[1]), float(p[2])
    cols = []
    for (a0, a1, a2), (c0, c1, c2) in zip(a, c):
        d0, d1, d2 = p0 - c0, p1 - c1, p2 - c2
        cols.append((a1 * d2 - a2 * d1, a2 * d0 - a0 * d2, a0 * d1 - a1 * d0, a0, a1, a2))
    return np.array(cols).T.copy()


def _log_from_parts(v0: float, v1: float, v2: float, trace: float, M) -> tuple[float, float, float]:
    """:func:`rotation_log` in scalar code, from vee(M − Mᵀ) = (v0, v1, v2) and tr M.

    The same formulas (Lynch & Park eq. 3.58-3.61); the rare branch near α = π, which needs the
    symmetric part of M (nine floats, row-major), is handed to :func:`rotation_log`.
    """
    s = 0.5 * math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    angle = math.atan2(s, 0.5 * (trace - 1.0))
    if angle < 1e-7:
        return 0.5 * v0, 0.5 * v1, 0.5 * v2  # first order: R ≈ I + [w]
    if math.pi - angle < 1e-3:
        w = rotation_log(np.array(M, dtype=float).reshape(3, 3))
        return float(w[0]), float(w[1]), float(w[2])
    k = angle / (2.0 * s)
    return k * v0, k * v1, k * v2


def _sigma_min_lower_bound(M: np.ndarray) -> float:
    """A lower bound on the smallest singular value of the n×n matrix M.

    With σ_1 ≥ … ≥ σ_n the singular values, σ_n = |det M| / (σ_1 ⋯ σ_{n−1}) and, by the inequality
    of arithmetic and geometric means, (σ_1 ⋯ σ_{n−1})² ≤ (‖M‖_F² / (n − 1))^(n−1), so

        σ_min(M) ≥ |det M| · ((n − 1) / ‖M‖_F²)^((n−1)/2).

    One LU factorisation (|det M| = ∏ |U_ii|) instead of an SVD. For the default arm over 1000
    random poses of the scenarios' workspace the bound is at least 2.6 % of σ_min (≥ 0.017), so it
    decides against any sensible ``singular_value_min`` and the SVD is only taken near a singularity.
    """
    n = M.shape[0]
    fro2 = float(np.vdot(M, M))
    lu, _, info = dgetrf(M)
    if info != 0 or not fro2 > 0.0:  # exactly singular
        return 0.0
    det = 1.0
    for u in lu.diagonal().tolist():
        det *= u
    return abs(det) * ((n - 1) / fro2) ** (0.5 * (n - 1))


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

    Each solve starts from the extrapolation of the last three solutions,
    q̂_{k+1} = 3 q_k − 3 q_{k−1} + q_{k−2} (the quadratic through them; the simulator samples the
    arm on a uniform grid, so the start is off by O(h³ q⃛) and one Newton step brings it below the
    tolerance), from 2 q_k − q_{k−1} with two solutions, and from the last solution after the first
    solve or a reset. When the extrapolated start fails (it overshot), the solve is repeated from
    the last solution.

    Parameters
    ----------
    geometry : ArmGeometry
    q0 : (6,), optional
        First warm start; default the home configuration.

    Attributes
    ----------
    solves, iterations : int
        Solves so far and the Newton steps they took (diagnostics, kept across :meth:`reset`).
    """

    def __init__(self, geometry: ArmGeometry, q0=None):
        self.geometry = geometry
        self._initial = np.zeros(N_JOINTS) if q0 is None else np.array(q0, dtype=float)
        self.q = self._initial.copy()
        self._history: list[list[float]] = []  # the last solutions, oldest first (at most three)
        self.solves = 0
        self.iterations = 0

    def _start(self) -> list[float]:
        h = self._history
        if len(h) >= 3:
            return [3.0 * (a - b) + c for a, b, c in zip(h[2], h[1], h[0])]
        if len(h) == 2:
            return [2.0 * a - b for a, b in zip(h[1], h[0])]
        return self.q.tolist()

    def solve(self, eta) -> np.ndarray:
        """Joint angles for pose η, continuous with the previous solution (not wrapped)."""
        try:
            q, n = self.geometry.solve_counted(eta, self._start())
        except SingularityError:
            if not self._history:
                raise
            q, n = self.geometry.solve_counted(eta, self.q)  # the prediction overshot: plain warm start
        self.solves += 1
        self.iterations += n
        self._history = self._history[-2:] + [q.tolist()]
        self.q = q
        return q.copy()

    def reset(self) -> None:
        """Restore the initial warm start."""
        self.q = self._initial.copy()
        self._history = []


def wrap_joints(q) -> np.ndarray:
    """Joint angles wrapped to (−π, π], as an absolute encoder reports them."""
    return np.asarray(wrap_angle(np.asarray(q, dtype=float)), dtype=float)
