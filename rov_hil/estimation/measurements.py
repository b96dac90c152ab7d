"""Measurement models of the estimator: arm pose (through forward kinematics) and depth.

Each model gives the predicted measurement h(x), its Jacobian H = ∂h/∂x, the measurement noise R and
the residual (angles wrapped). The arm's six joint angles are turned into a pose measurement
z = η(q) by forward kinematics; the joint noise maps to the pose through the FK Jacobian,

    R_arm = J_q Σ_q J_qᵀ,   Σ_q = σ_q² I,   σ_q² = σ_noise² + Δ²/12               (first order)

so h(x) = [p, Θ] is linear in the state and the arm update costs the same as a pose fix. The depth
sensor at body position r_s measures d = (p + R(Θ) r_s)_z − z_surface.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rov_hil.arm import ArmGeometry
from rov_hil.estimation.process import N_STATE
from rov_hil.estimation.specs import ArmEncoderSpec, DepthSpec
from rov_hil.kinematics import wrap

_H_POSE = np.zeros((6, N_STATE))
_H_POSE[:, :6] = np.eye(6)


@dataclass(frozen=True)
class Measurement:
    """One linearised measurement, ready for the filter update.

    Attributes
    ----------
    z : (m,) array
        Measured value.
    R : (m, m) array
        Measurement noise covariance.
    name : str
        Sensor name (``"arm"``, ``"depth"``).
    t : float
        [s] sample time.
    """

    z: np.ndarray
    R: np.ndarray
    name: str
    t: float


def pose_residual(z: np.ndarray, hx: np.ndarray) -> np.ndarray:
    """y = z − h(x) with the three angle components wrapped to (−π, π]."""
    z0, z1, z2, z3, z4, z5 = np.asarray(z, dtype=float).tolist()
    h0, h1, h2, h3, h4, h5 = np.asarray(hx, dtype=float).tolist()
    return np.array([z0 - h0, z1 - h1, z2 - h2, wrap(z3 - h3), wrap(z4 - h4), wrap(z5 - h5)])


def pose_hx(x: np.ndarray) -> np.ndarray:
    """h(x) = [p, Θ] for the arm pose measurement."""
    return x[:6]


def pose_H(x: np.ndarray) -> np.ndarray:
    """H = [I₆ 0] for the arm pose measurement."""
    return _H_POSE


class ArmPoseModel:
    """Arm joint angles → pose measurement with first-order covariance (module docstring).

    R_arm varies slowly with the arm's configuration, so it is recomputed only when a joint has
    moved more than :attr:`refresh_rad` since the last computation (a 2 % change of R at most
    for this geometry); FK itself runs for every sample. :attr:`refreshes` counts the
    recomputations (diagnostics).
    """

    refresh_rad = 0.01

    def __init__(self, geometry: ArmGeometry, spec: ArmEncoderSpec):
        self.geometry = geometry
        self.joint_variance = spec.variance_rad2
        self._q_ref: list[float] | None = None
        self._R: np.ndarray | None = None
        self.refreshes = 0

    def measurement(self, joints, t: float) -> Measurement:
        """FK of the joint angles and R_arm = σ_q² J_q J_qᵀ.

        Raises
        ------
        SingularityError
            If the joints give a pose with pitch at ±90° (the caller counts and drops it).
        """
        q = np.asarray(joints, dtype=float).tolist()  # Python floats: the refresh test is six compares
        ref = self._q_ref
        if ref is None or len(q) != len(ref) or max(abs(a - b) for a, b in zip(q, ref)) > self.refresh_rad:
            eta, J = self.geometry.forward_with_jacobian(q)
            self._q_ref, self._R = q, self.joint_variance * (J @ J.T)
            self.refreshes += 1
        else:
            eta = self.geometry.forward(q)
        assert self._R is not None  # set with the reference joints above
        return Measurement(eta, self._R, "arm", t)


class DepthModel:
    """d = (p + R(Θ) r_s)_z − z_surface (module docstring)."""

    def __init__(self, spec: DepthSpec):
        self.r = np.asarray(spec.position_m, dtype=float)
        self.surface_z = float(spec.surface_z_m)
        self.R = np.array([[spec.noise_m**2]])

    def measurement(self, depth: float, t: float) -> Measurement:
        return Measurement(np.array([float(depth)]), self.R, "depth", t)

    def hx(self, x: np.ndarray) -> np.ndarray:
        """Predicted depth; the z row of R is [−sθ, cθ sφ, cθ cφ]."""
        phi, theta = float(x[3]), float(x[4])
        rz = (-math.sin(theta) * self.r[0] + math.cos(theta) * math.sin(phi) * self.r[1]
              + math.cos(theta) * math.cos(phi) * self.r[2])
        return np.array([float(x[2]) + rz - self.surface_z])

    def H(self, x: np.ndarray) -> np.ndarray:
        """∂h/∂x: 1 for z, and the attitude terms of the lever arm."""
        phi, theta = float(x[3]), float(x[4])
        cf, sf, ct, st = math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta)
        H = np.zeros((1, N_STATE))
        H[0, 2] = 1.0
        H[0, 3] = ct * cf * self.r[1] - ct * sf * self.r[2]
        H[0, 4] = -ct * self.r[0] - st * sf * self.r[1] - st * cf * self.r[2]
        return H
