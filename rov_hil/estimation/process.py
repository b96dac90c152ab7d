"""IMU-driven process model of the estimator: strapdown kinematics with bias states.

State (15): x = [p_n (3), Θ (3), v_b (3), b_g (3), b_a (3)]
  p_n = [x, y, z]  position of CO in NED [m]
  Θ   = [φ, θ, ψ]  zyx Euler angles [rad]; ψ is kept continuous (not wrapped) inside the filter
  v_b = [u, v, w]  linear body velocity [m/s]
  b_g, b_a         gyro [rad/s] and accelerometer [m/s²] biases

The IMU measures ω_m = ω + b_g + n_g and f_m = v̇_b + ω×v_b − Rᵀ g_n + b_a + n_a with
g_n = [0, 0, g]. Solving for the rates gives the continuous model

    ṗ  = R(Θ) v_b                                     (Fossen 2021 eq. 2.40, linear part)
    Θ̇  = T_Θ(φ, θ) ω,              ω = ω_m − b_g − n_g    (Fossen 2021 eq. 2.28)
    v̇_b = f − ω × v_b + R(Θ)ᵀ g_n,  f = f_m − b_a − n_a
    ḃ_g = w_g,  ḃ_a = w_a                              (bias random walks)

The IMU samples are inputs, not measurements ("IMU-driven prediction"); the model of the vehicle's
dynamics is not used, so a wrong nominal model cannot bias the estimate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rov_hil.kinematics import COS_THETA_MIN
from rov_hil.errors import SingularityError

N_STATE = 15
POS = slice(0, 3)
ATT = slice(3, 6)
VEL = slice(6, 9)
BG = slice(9, 12)
BA = slice(12, 15)
POSE = slice(0, 6)


@dataclass(frozen=True)
class ProcessNoise:
    """Continuous-time noise densities of the IMU inputs and of the bias walks.

    Attributes
    ----------
    gyro : float
        [rad/s/√Hz] gyro white noise density.
    accel : float
        [m/s²/√Hz] accelerometer white noise density.
    gyro_bias_walk : float
        [rad/s²/√Hz] gyro bias random walk.
    accel_bias_walk : float
        [m/s³/√Hz] accelerometer bias random walk.
    """

    gyro: float
    accel: float
    gyro_bias_walk: float
    accel_bias_walk: float

    @property
    def diagonal(self) -> np.ndarray:
        """diag(Q_c) = [σ_g² ×3, σ_a² ×3, σ_bg² ×3, σ_ba² ×3]."""
        return np.repeat([self.gyro**2, self.accel**2, self.gyro_bias_walk**2, self.accel_bias_walk**2], 3)


def _cos_theta(theta: float) -> float:
    c = math.cos(theta)
    if abs(c) < COS_THETA_MIN:
        raise SingularityError(
            f"estimator state: Euler-angle singularity, |cos(theta)| = {abs(c):.3g} < {COS_THETA_MIN}"
        )
    return c


def state_derivative(x, omega, f, g: float) -> list[float]:
    """ẋ of the module's model for bias-corrected inputs ω = ω_m − b_g and f = f_m − b_a.

    Scalar code (Python floats): at 15 states it is faster than numpy's per-call overhead.

    Parameters
    ----------
    x : sequence of 15 floats
        State (only p, Θ, v are used; the biases are constant in the mean).
    omega, f : sequences of 3 floats
        [rad/s], [m/s²] corrected angular rate and specific force.
    g : float
        [m/s²] gravity.
    """
    phi, theta, psi = x[3], x[4], x[5]
    u, v, w = x[6], x[7], x[8]
    p, q, r = omega
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = _cos_theta(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    # ṗ = R v  (Fossen 2021 eq. 2.18 rows)
    xd = cp * ct * u + (-sp * cf + cp * st * sf) * v + (sp * sf + cp * cf * st) * w
    yd = sp * ct * u + (cp * cf + sf * st * sp) * v + (-cp * sf + st * sp * cf) * w
    zd = -st * u + ct * sf * v + ct * cf * w
    # Θ̇ = T_Θ ω
    a = sf * q + cf * r
    phid = p + st / ct * a
    thetad = cf * q - sf * r
    psid = a / ct
    # v̇ = f − ω×v + Rᵀ g_n,  Rᵀ g_n = g [−sθ, cθ sφ, cθ cφ]
    ud = f[0] - (q * w - r * v) - g * st
    vd = f[1] - (r * u - p * w) + g * ct * sf
    wd = f[2] - (p * v - q * u) + g * ct * cf
    return [xd, yd, zd, phid, thetad, psid, ud, vd, wd]


def integrate(x: np.ndarray, gyro, accel, dt: float, g: float, k1=None) -> np.ndarray:
    """Propagate the mean over dt with constant IMU input: one midpoint (RK2) step.

    Parameters
    ----------
    x : (15,) array
        State at the start of the interval.
    gyro, accel : sequences of 3 floats
        [rad/s], [m/s²] raw IMU input (mean over the interval); the state's biases are removed here.
    dt : float
        [s] interval.
    k1 : sequence of 9 floats, optional
        ẋ at the start, if the caller has it already (:func:`transition_and_rate`).

    Returns
    -------
    (15,) array
        State at the end (biases unchanged: their mean is constant).
    """
    xl = x.tolist()
    omega = (gyro[0] - xl[9], gyro[1] - xl[10], gyro[2] - xl[11])
    f = (accel[0] - xl[12], accel[1] - xl[13], accel[2] - xl[14])
    if k1 is None:
        k1 = state_derivative(xl, omega, f, g)
    h = 0.5 * dt
    mid = [xl[i] + h * k1[i] for i in range(9)]
    k2 = state_derivative(mid, omega, f, g)
    return np.array([xl[i] + dt * k2[i] for i in range(9)] + xl[9:])


def _index(rows, cols, n_cols):
    return [r * n_cols + c for r in rows for c in cols]


# flat indices of the structurally non-zero entries of A, in the order the values are listed
_A_IDX = np.array(
    _index(range(0, 3), range(3, 9), N_STATE)  # ∂ṗ/∂Θ, ∂ṗ/∂v
    + _index(range(3, 6), range(3, 5), N_STATE)  # ∂Θ̇/∂(φ, θ)
    + _index(range(3, 6), range(9, 12), N_STATE)  # ∂Θ̇/∂b_g
    + _index(range(6, 9), range(3, 5), N_STATE)  # ∂v̇/∂(φ, θ)
    + _index(range(6, 9), range(6, 12), N_STATE)  # ∂v̇/∂v, ∂v̇/∂b_g
    + [(6 + i) * N_STATE + 12 + i for i in range(3)]  # ∂v̇/∂b_a = −I
)


def _jacobian_values(x: np.ndarray, gyro, g: float, accel=None) -> tuple[list, tuple, tuple, list | None]:
    """Structural non-zeros of A (in :data:`_A_IDX` order), T_Θ, v, and with ``accel`` also ẋ of
    :func:`state_derivative` at x from the same sines and cosines (scalar code, the same
    floating-point operations as there), else None."""
    xl = x.tolist()
    phi, theta, psi = xl[3], xl[4], xl[5]
    u, v, w = xl[6], xl[7], xl[8]
    p, q, r = gyro[0] - xl[9], gyro[1] - xl[10], gyro[2] - xl[11]
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = _cos_theta(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    tt = st / ct
    r00, r01, r02 = cp * ct, -sp * cf + cp * st * sf, sp * sf + cp * cf * st
    r10, r11, r12 = sp * ct, cp * cf + sf * st * sp, -cp * sf + st * sp * cf
    r20, r21, r22 = -st, ct * sf, ct * cf
    # ∂(R v)/∂φ = R (e_x × v),  e_x × v = [0, −w, v]
    dphi = (-r01 * w + r02 * v, -r11 * w + r12 * v, -r21 * w + r22 * v)
    # ∂(R v)/∂θ = R_z R_y (e_y × R_x v)
    wx2 = sf * v + cf * w  # third component of R_x v
    s0, s2 = wx2, -u  # e_y × R_x v = [wx2, 0, −u]
    ry0, ry2 = ct * s0 + st * s2, -st * s0 + ct * s2
    dth = (cp * ry0, sp * ry0, ry2)
    # ∂(R v)/∂ψ = e_z × (R v)
    rv0 = r00 * u + r01 * v + r02 * w
    rv1 = r10 * u + r11 * v + r12 * w
    # T_Θ ω derivatives
    a = sf * q + cf * r
    b = cf * q - sf * r
    ic = 1.0 / ct
    T = ((1.0, sf * tt, cf * tt), (0.0, cf, -sf), (0.0, sf * ic, cf * ic))
    (_, t01, t02), (t10, t11, t12), (t20, t21, t22) = T
    A_vals = [
        dphi[0], dth[0], -rv1, r00, r01, r02,
        dphi[1], dth[1], rv0, r10, r11, r12,
        dphi[2], dth[2], 0.0, r20, r21, r22,
        tt * b, a * ic * ic,
        -a, 0.0,
        b * ic, a * st * ic * ic,
        -1.0, -t01, -t02,
        -t10, -t11, -t12,
        -t20, -t21, -t22,
        0.0, -g * ct,
        g * ct * cf, -g * st * sf,
        -g * ct * sf, -g * st * cf,
        0.0, r, -q, 0.0, w, -v,  # −S(ω) | −S(v)
        -r, 0.0, p, -w, 0.0, u,
        q, -p, 0.0, v, -u, 0.0,
        -1.0, -1.0, -1.0,
    ]
    if accel is None:
        return A_vals, T, (u, v, w), None
    f0, f1, f2 = accel[0] - xl[12], accel[1] - xl[13], accel[2] - xl[14]
    xdot = [rv0, rv1, r20 * u + r21 * v + r22 * w,  # ṗ = R v
            p + tt * a, b, a / ct,  # Θ̇ = T_Θ ω
            f0 - (q * w - r * v) - g * st, f1 - (r * u - p * w) + g * ct * sf, f2 - (p * v - q * u) + g * ct * cf]
    return A_vals, T, (u, v, w), xdot


def process_jacobians(x: np.ndarray, gyro, accel, g: float) -> tuple[np.ndarray, np.ndarray]:
    """A = ∂ẋ/∂x (15×15) and the noise input matrix G (15×12) for noise [n_g, n_a, w_g, w_a].

    Blocks (module docstring; S(a) b = a × b):
      ∂ṗ/∂Θ = [R S(e_x) v, R_z R_y S(e_y) R_x v, S(e_z) R v],  ∂ṗ/∂v = R
      ∂Θ̇/∂(φ, θ) from T_Θ ω,  ∂Θ̇/∂b_g = −T_Θ
      ∂v̇/∂(φ, θ) from Rᵀ g_n,  ∂v̇/∂v = −S(ω),  ∂v̇/∂b_g = −S(v),  ∂v̇/∂b_a = −I
      G: Θ̇ ← −T_Θ n_g;  v̇ ← −S(v) n_g − n_a;  ḃ_g ← w_g;  ḃ_a ← w_a
    """
    A_vals, T, (u, v, w), _ = _jacobian_values(x, gyro, g)
    A = np.zeros(N_STATE * N_STATE)
    A[_A_IDX] = A_vals
    G = np.zeros((N_STATE, 12))
    G[3:6, 0:3] = np.negative(T)
    G[6:9, 0:3] = ((0.0, w, -v), (-w, 0.0, u), (v, -u, 0.0))  # −S(v)
    G[6:9, 3:6] = -np.eye(3)
    G[9:15, 6:12] = np.eye(6)
    return A.reshape(N_STATE, N_STATE), G


def process_noise(x: np.ndarray, gyro, dt: float, noise: ProcessNoise) -> np.ndarray:
    """Q_d = G Q_c Gᵀ Δt (15×15) in closed form (:func:`process_jacobians` for G):

    Q_ΘΘ = σ_g² T Tᵀ, Q_Θv = σ_g² T S(v)ᵀ,
    Q_vv = σ_g² S(v) S(v)ᵀ + σ_a² I = σ_g² (|v|² I − v vᵀ) + σ_a² I,
    Q_bg = σ_bg² I, Q_ba = σ_ba² I, each times Δt.
    """
    _, T, v, _ = _jacobian_values(x, gyro, 9.81)  # gravity does not enter Q
    return _noise_from(T, v, dt, noise)


def _noise_from(T, v, dt: float, noise: ProcessNoise) -> np.ndarray:
    qg, qa = noise.gyro**2 * dt, noise.accel**2 * dt
    (t00, t01, t02), (t10, t11, t12), (t20, t21, t22) = T
    u, vv, w = v
    # T Tᵀ (symmetric), T S(v)ᵀ with S(v)ᵀ = [[0, w, −v], [−w, 0, u], [v, −u, 0]], |v|² I − v vᵀ
    a00, a01 = t00 * t00 + t01 * t01 + t02 * t02, t00 * t10 + t01 * t11 + t02 * t12
    a02 = t00 * t20 + t01 * t21 + t02 * t22
    a11, a12 = t10 * t10 + t11 * t11 + t12 * t12, t10 * t20 + t11 * t21 + t12 * t22
    a22 = t20 * t20 + t21 * t21 + t22 * t22
    b00, b01, b02 = -t01 * w + t02 * vv, t00 * w - t02 * u, -t00 * vv + t01 * u
    b10, b11, b12 = -t11 * w + t12 * vv, t10 * w - t12 * u, -t10 * vv + t11 * u
    b20, b21, b22 = -t21 * w + t22 * vv, t20 * w - t22 * u, -t20 * vv + t21 * u
    n2 = u * u + vv * vv + w * w
    c00, c11, c22 = qg * (n2 - u * u) + qa, qg * (n2 - vv * vv) + qa, qg * (n2 - w * w) + qa
    c01, c02, c12 = -qg * u * vv, -qg * u * w, -qg * vv * w
    bg, ba = noise.gyro_bias_walk**2 * dt, noise.accel_bias_walk**2 * dt
    Q = np.zeros(N_STATE * N_STATE)
    Q[_Q_IDX] = [
        qg * a00, qg * a01, qg * a02, qg * a01, qg * a11, qg * a12, qg * a02, qg * a12, qg * a22,  # ΘΘ
        qg * b00, qg * b01, qg * b02, qg * b10, qg * b11, qg * b12, qg * b20, qg * b21, qg * b22,  # Θv
        qg * b00, qg * b10, qg * b20, qg * b01, qg * b11, qg * b21, qg * b02, qg * b12, qg * b22,  # vΘ
        c00, c01, c02, c01, c11, c12, c02, c12, c22,  # vv
        bg, bg, bg, ba, ba, ba,
    ]
    return Q.reshape(N_STATE, N_STATE)


_Q_IDX = np.array(
    _index(range(3, 6), range(3, 6), N_STATE) + _index(range(3, 6), range(6, 9), N_STATE)
    + _index(range(6, 9), range(3, 6), N_STATE) + _index(range(6, 9), range(6, 9), N_STATE)
    + [i * (N_STATE + 1) for i in range(9, 15)]
)


def discrete_transition(x: np.ndarray, gyro, accel, dt: float, g: float,
                        noise: ProcessNoise) -> tuple[np.ndarray, np.ndarray]:
    """F = I + A Δt and Q_d = G Q_c Gᵀ Δt (first-order discretisation, Δt ≤ the covariance interval).

    Both filled from their structural non-zeros (scalar code, one indexed assignment each); the
    scaling by Δt and the identity are two in-place operations on the whole of F.
    """
    return transition_and_rate(x, gyro, accel, dt, g, noise)[:2]


def transition_and_rate(x: np.ndarray, gyro, accel, dt: float, g: float,
                        noise: ProcessNoise) -> tuple[np.ndarray, np.ndarray, list | None]:
    """:func:`discrete_transition` and ẋ at x (the first stage of :func:`integrate`), sharing the
    trigonometry of the linearisation point."""
    A_vals, T, v, xdot = _jacobian_values(x, gyro, g, accel)
    F = np.zeros(N_STATE * N_STATE)
    F[_A_IDX] = A_vals
    F *= dt
    F[:: N_STATE + 1] += 1.0  # + I (a strided view of the flat array: its diagonal)
    return F.reshape(N_STATE, N_STATE), _noise_from(T, v, dt, noise), xdot
