"""Two filter cores on filterpy behind one small interface: EKF and UKF (DESIGN §7).

Both share the process model of :mod:`rov_hil.estimation.process` and the measurement models of
:mod:`rov_hil.estimation.measurements`; they differ only in how mean and covariance are carried
through the non-linearities. Each core offers

    predict(gyro, accel, dt)                          mean and covariance over dt, constant IMU input
    update(meas, hx, H, residual, gate) -> (ok, d²)   Mahalanobis-gated update at the current time

where d² = yᵀ S⁻¹ y is the normalised innovation squared of the candidate measurement, taken from
the y and S⁻¹ filterpy computes in its update; when d² exceeds ``gate`` the measurement is rejected
and the prior (x, P) is put back unchanged.
"""

from __future__ import annotations

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter, MerweScaledSigmaPoints, UnscentedKalmanFilter

from rov_hil.estimation.measurements import Measurement
from rov_hil.estimation.process import N_STATE, ProcessNoise, discrete_transition, integrate, process_noise


class _StrapdownEKF(ExtendedKalmanFilter):
    """filterpy's EKF with the mean propagated by the strapdown model (filterpy: override predict_x)."""

    def __init__(self, g: float):
        super().__init__(dim_x=N_STATE, dim_z=6)
        self.g = g
        self.x = np.zeros(N_STATE)

    def predict_x(self, u=0):
        gyro, accel, dt = u
        self.x = integrate(self.x, gyro, accel, dt, self.g)


class EkfCore:
    """Extended Kalman filter: F, Q from the analytic Jacobians, Joseph-form update (filterpy)."""

    name = "ekf"

    def __init__(self, noise: ProcessNoise, g: float):
        self.noise = noise
        self.g = g
        self.kf = _StrapdownEKF(g)

    @property
    def x(self) -> np.ndarray:
        return self.kf.x

    @property
    def P(self) -> np.ndarray:
        return self.kf.P

    def set_state(self, x: np.ndarray, P: np.ndarray) -> None:
        self.kf.x = np.array(x, dtype=float)
        self.kf.P = np.array(P, dtype=float)

    def predict(self, gyro, accel, dt: float) -> None:
        # linearise at the start of the interval, then x = f(x, u), P = F P Fᵀ + Q
        self.kf.F, self.kf.Q = discrete_transition(self.kf.x, gyro, accel, dt, self.g, self.noise)
        self.kf.predict(u=(gyro, accel, dt))

    def update(self, meas: Measurement, hx, H, residual, gate: float) -> tuple[bool, float]:
        kf = self.kf
        prior = kf.x, kf.P  # filterpy's update binds new arrays, so these stay the prior
        # y = z − h(x); S = H P Hᵀ + R; K = P Hᵀ S⁻¹; x = x + K y; P = (I − KH) P (I − KH)ᵀ + K R Kᵀ
        kf.update(meas.z, HJacobian=H, Hx=hx, R=meas.R, residual=residual)
        d2 = float(kf.y @ kf.SI @ kf.y)  # Mahalanobis distance² of the innovation
        if not d2 <= gate:
            kf.x, kf.P = prior  # gate: reject, prior restored untouched
            return False, d2
        return True, d2


class UkfCore:
    """Unscented Kalman filter (Van der Merwe scaled sigma points, filterpy).

    The process function integrates each sigma point with the same strapdown model; the process
    noise Q is the same linearised G Q_c Gᵀ Δt as the EKF's, so the two differ only in the
    propagation of the mean and covariance.
    """

    name = "ukf"

    def __init__(self, noise: ProcessNoise, g: float, alpha: float = 1.0, beta: float = 2.0, kappa: float = 0.0):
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

    def predict(self, gyro, accel, dt: float) -> None:
        self.kf.Q = process_noise(self.kf.x, gyro, dt, self.noise)  # the same Q_d as the EKF's
        self.kf.predict(dt=dt, gyro=gyro, accel=accel)
        self._sigmas_current = True  # filterpy redraws the sigma points from the prior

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
