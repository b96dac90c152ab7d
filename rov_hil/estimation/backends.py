"""Two filter cores behind one small interface: EKF (the project's own) and UKF (filterpy).

Both share the process model of :mod:`rov_hil.estimation.process` and the measurement models of
:mod:`rov_hil.estimation.measurements`; they differ only in how mean and covariance are carried
through the non-linearities. Each core offers

    predict(gyro, accel, dt)                          mean and covariance over dt, constant IMU input
    update(meas, hx, H, residual, gate) -> (ok, d²)   Mahalanobis-gated update at the current time
    update_pose(meas, gate) -> (ok, d²)               the same for the arm pose, h(x) = [p, Θ]

where d² = yᵀ S⁻¹ y is the normalised innovation squared of the candidate measurement; when d²
exceeds ``gate`` the measurement is rejected and (x, P) stay the prior.

The EKF holds x and P as plain arrays. Its prediction is the strapdown mean x = f(x, u) with
P = F P Fᵀ + Q from the analytic Jacobians; its two measurements fuse in closed form (a general
15×15 Joseph-form update with a checked inverse takes about three times as long here):

* Arm pose, H = [I₆ 0]: S = P_ηη + R = L Lᵀ (Cholesky), V = L⁻¹ P_η·, w = L⁻¹ y; then
  d² = wᵀw, x⁺ = x + Vᵀw (= x + K y) and P⁺ = P − VᵀV (= P − K S Kᵀ), symmetric by construction;
  all three come out of the one product [V w]ᵀ[V w]. The factor and the triangular inverse are
  direct LAPACK calls (``dpotrf``, ``dtrtri``): ``numpy.linalg`` costs 5–10× more per call at
  6×6, and a triangular solve with 16 right-hand sides (``dtrtrs``) showed millisecond outliers
  on the loaded 2-core machine that disappear with ``OPENBLAS_NUM_THREADS=1`` (OpenBLAS threads it).
* Any scalar measurement (depth), row h: s = h P hᵀ + r, x⁺ = x + P hᵀ y / s,
  P⁺ = P − (P hᵀ)(P hᵀ)ᵀ / s.

With the optimal gain both equal the Joseph form (I − KH) P (I − KH)ᵀ + K R Kᵀ up to rounding
(Simon 2006, *Optimal State Estimation*, ch. 5); the Joseph form guards a sub-optimal gain, which
these updates never use. The gate is tested before x and P are replaced, so a rejection needs no
copy of the prior. filterpy's ``ExtendedKalmanFilter`` carried this state until every step it ran
had become the project's: the tests hold the EKF to it as their oracle (filterpy is in the ``ukf``
and ``test`` extras, so the vehicle's install needs no plotting stack, which filterpy requires).

Where numba imports, the EKF's prediction and pose update run compiled
(:mod:`rov_hil.estimation.filter_kernels`, the same formulas); the code here is their oracle and
their fallback. The UKF is filterpy's (Van der Merwe sigma points), imported when one is built.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy.linalg.lapack import dpotrf, dtrtri

from rov_hil.errors import ConfigError, SingularityError
from rov_hil.estimation.measurements import Measurement, pose_H, pose_hx, pose_residual
from rov_hil.estimation.process import N_STATE, ProcessNoise, integrate, process_noise, transition_and_rate
from rov_hil.jit import kernels
from rov_hil.kinematics import COS_THETA_MIN, wrap


def _load_kernels():
    """The compiled kernels of this module (:mod:`rov_hil.estimation.filter_kernels`), imported when first built (numba)."""
    from rov_hil.estimation import filter_kernels  # noqa: PLC0415

    return filter_kernels


class EkfCore:
    """Extended Kalman filter: F, Q from the analytic Jacobians, closed-form updates (module docstring)."""

    name = "ekf"

    def __init__(self, noise: ProcessNoise, g: float):
        self.noise = noise
        self.g = g
        self.x = np.zeros(N_STATE)
        self.P = np.eye(N_STATE)
        self._B = np.empty((6, N_STATE + 1))  # [P_η· | y], right-hand sides of the pose update
        # the compiled prediction and pose update (rov_hil.estimation.filter_kernels), or None
        self._kernels: Any = kernels(_load_kernels)
        self._noise_arrays: dict = {}
        if self._kernels is not None:  # numba loads a kernel on its first call: here, not on a tick
            x, P = self.x.copy(), self.P.copy()
            self._kernels.ekf_predict(x, P, np.zeros(3), np.zeros(3), 0.005, float(self.g), np.ones(4))
            self._kernels.ekf_update_pose(x, P, np.zeros(6), np.eye(6), 1.0)

    def set_state(self, x: np.ndarray, P: np.ndarray) -> None:
        self.x = np.array(x, dtype=float)
        self.P = np.array(P, dtype=float)

    def predict(self, gyro, accel, dt: float, noise: ProcessNoise | None = None) -> None:
        """x = f(x, u), P = F P Fᵀ + Q over dt; ``noise`` replaces the IMU's densities (coasting)."""
        if self._kernels is not None:
            self._predict_compiled(gyro, accel, dt, noise or self.noise)
            return
        # linearise at the start of the interval (F, Q and ẋ there), then x = f(x, u), P = F P Fᵀ + Q
        F, Q, xdot = transition_and_rate(self.x, gyro, accel, dt, self.g, noise or self.noise)
        self.x = integrate(self.x, gyro, accel, dt, self.g, xdot)
        self.P = (F @ self.P) @ F.T + Q

    def _predict_compiled(self, gyro, accel, dt: float, noise: ProcessNoise) -> None:
        """:meth:`predict` by :func:`rov_hil.estimation.filter_kernels.ekf_predict` (F and Q stay inside)."""
        q = self._noise_arrays.get(noise)
        if q is None:
            q = self._noise_arrays[noise] = np.array(
                [noise.gyro, noise.accel, noise.gyro_bias_walk, noise.accel_bias_walk], dtype=float)
        x, P, status, c = self._kernels.ekf_predict(self.x, self.P, np.asarray(gyro, dtype=float),
                                                    np.asarray(accel, dtype=float), float(dt), float(self.g), q)
        if status != 0:
            raise SingularityError(
                f"estimator state: Euler-angle singularity, |cos(theta)| = {abs(c):.3g} < {COS_THETA_MIN}")
        self.x, self.P = x, P

    def update_pose(self, meas: Measurement, gate: float) -> tuple[bool, float]:
        """Arm pose update, h(x) = [p, Θ], H = [I₆ 0], angles wrapped (module docstring)."""
        x, P = self.x, self.P
        if self._kernels is not None:  # rov_hil.estimation.filter_kernels.ekf_update_pose, compiled
            x, P, status, d2 = self._kernels.ekf_update_pose(x, P, np.asarray(meas.z, dtype=float),
                                                             np.asarray(meas.R, dtype=float), float(gate))
            if status == 0:
                self.x, self.P = x, P
            return status == 0, d2
        z, h = meas.z.tolist(), x[:6].tolist()
        # y = z − h(x), angles wrapped (pose_residual in scalar code)
        y = [z[0] - h[0], z[1] - h[1], z[2] - h[2], wrap(z[3] - h[3]), wrap(z[4] - h[4]), wrap(z[5] - h[5])]
        S = P[:6, :6] + meas.R  # S = H P Hᵀ + R
        L, info = dpotrf(S, lower=1)  # S = L Lᵀ (upper triangle zeroed)
        if info == 0:
            Li, info = dtrtri(L, lower=1)  # L⁻¹
        if info != 0:
            return False, math.inf  # S not positive definite: the covariance is broken, do not fuse
        B = self._B
        B[:, :N_STATE] = P[:6]
        B[:, N_STATE] = y
        W = Li @ B  # [V | w] = L⁻¹ [P_η· | y]
        G = W.T @ W  # [[VᵀV, Vᵀw], [wᵀV, wᵀw]] in one product
        d2 = float(G[N_STATE, N_STATE])  # d² = wᵀw = yᵀ S⁻¹ y
        if not d2 <= gate:
            return False, d2  # gate: reject, prior untouched
        self.x = x + G[:N_STATE, N_STATE]  # x = x + K y = x + Vᵀw,  K = P Hᵀ S⁻¹
        self.P = P - G[:N_STATE, :N_STATE]  # P = P − K S Kᵀ = P − VᵀV
        return True, d2

    def update(self, meas: Measurement, hx, H, residual, gate: float) -> tuple[bool, float]:
        """Gated update for a scalar h(x) with Jacobian row h = H(x) and residual(z, h) (module docstring).

        The EKF's measurements are the arm pose (:meth:`update_pose`) and scalars (depth); a
        measurement of more dimensions is refused with ``ValueError``, not fused by a slower form.
        """
        if len(meas.z) != 1:
            raise ValueError(f"EkfCore.update fuses scalar measurements (the pose has update_pose); got {len(meas.z)}")
        x, P = self.x, self.P
        y = float(residual(meas.z, hx(x))[0])  # y = z − h(x)
        h = H(x)[0]
        ph = P @ h  # P hᵀ
        s = float(h @ ph) + float(meas.R[0, 0])  # s = h P hᵀ + r
        if not s > 0.0:
            return False, math.inf
        d2 = y * y / s
        if not d2 <= gate:
            return False, d2
        self.x = x + ph * (y / s)  # x = x + K y,  K = P hᵀ / s
        self.P = P - np.outer(ph, ph) * (1.0 / s)  # P = P − K s Kᵀ
        return True, d2


class UkfCore:
    """Unscented Kalman filter (Van der Merwe scaled sigma points, filterpy).

    The process function integrates each sigma point with the same strapdown model; the process
    noise Q is the same linearised G Q_c Gᵀ Δt as the EKF's, so the two differ only in the
    propagation of the mean and covariance.
    """

    name = "ukf"

    def __init__(self, noise: ProcessNoise, g: float, alpha: float = 1.0, beta: float = 2.0, kappa: float = 0.0):
        try:
            from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter  # noqa: PLC0415
        except ImportError as exc:
            raise ConfigError("estimator 'ukf' needs filterpy: pip install 'rov_hil[ukf]'") from exc
        self.noise = noise
        self.g = g
        points = MerweScaledSigmaPoints(N_STATE, alpha=alpha, beta=beta, kappa=kappa)
        self.kf = UnscentedKalmanFilter(dim_x=N_STATE, dim_z=6, dt=0.01, hx=lambda x: x[:6], fx=self._fx,
                                        points=points)
        self._sigmas_current = False

    def _fx(self, x, dt, gyro=(0.0, 0.0, 0.0), accel=(0.0, 0.0, 0.0)):
        return integrate(x, gyro, accel, dt, self.g)

    @property
    def x(self) -> np.ndarray:
        return self.kf.x

    @property
    def P(self) -> np.ndarray:
        return self.kf.P

    def set_state(self, x: np.ndarray, P: np.ndarray) -> None:
        self.kf.x = np.array(x, dtype=float)
        self.kf.P = np.array(P, dtype=float)
        self._sigmas_current = False

    def predict(self, gyro, accel, dt: float, noise: ProcessNoise | None = None) -> None:
        self.kf.Q = process_noise(self.kf.x, gyro, dt, noise or self.noise)  # the same Q_d as the EKF's
        self.kf.predict(dt=dt, gyro=gyro, accel=accel)
        self._sigmas_current = True  # filterpy redraws the sigma points from the prior

    def update_pose(self, meas: Measurement, gate: float) -> tuple[bool, float]:
        """Arm pose update through the sigma points (h(x) = [p, Θ], angles wrapped)."""
        return self.update(meas, pose_hx, pose_H, pose_residual, gate)

    def update(self, meas: Measurement, hx, H, residual, gate: float) -> tuple[bool, float]:
        kf = self.kf
        if not self._sigmas_current:  # an update since the last predict: redraw from (x, P)
            kf.sigmas_f = kf.points_fn.sigma_points(kf.x, kf.P)
        prior = kf.x, kf.P  # filterpy's update binds new arrays, so these stay the prior
        kf.residual_z = residual
        kf.update(meas.z, R=meas.R, hx=hx)
        d2 = float(kf.y @ kf.SI @ kf.y)
        if not d2 <= gate:
            kf.x, kf.P = prior  # gate: reject; the sigma points still describe the prior
            return False, d2
        self._sigmas_current = False
        return True, d2
