"""Pieces shared by the sliding-mode controllers (Hoang & Kreuzer §3).

    s      = ė + Λ e                                   (eq. 10)
    η̇_r    = η̇_d − Λ e,   η̈_r = η̈_d − Λ ė
    τ_cont = M_0η η̈_r + C_0η η̇_r + D_0η η̇ + g_0η      (eq. 15)
    sat(x) = (2/π) arctan(c x)                         (eq. 17)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rov_hil.control.reference import ReferenceSample
from rov_hil.kinematics import wrap_angle
from rov_hil.model import EarthFrameTerms

_TWO_OVER_PI = 2.0 / math.pi


def sat(x, c):
    """Smooth sign, (2/π) arctan(c x), element-wise (Hoang & Kreuzer eq. 17)."""
    return _TWO_OVER_PI * np.arctan(c * x)


@dataclass(frozen=True)
class SlidingState:
    """Errors and the sliding variable at one tick (earth frame)."""

    e: np.ndarray  # η − η_d, angles wrapped
    e_dot: np.ndarray  # η̇ − η̇_d
    s: np.ndarray  # eq. 10
    eta_dot: np.ndarray  # η̇ = J ν
    eta_r_dot: np.ndarray
    eta_r_ddot: np.ndarray


def sliding_state(eta, nu, J: np.ndarray, ref: ReferenceSample, lam: np.ndarray, lam_i=None, xi=None) -> SlidingState:
    """e, ė, s = ė + Λe and the reference velocities η̇_r, η̈_r (eq. 10); with ``lam_i`` and ``xi``
    (Λ_I, ξ = ∫e dt) the integral surface s = ė + Λe + Λ_I ξ, η̇_r = η̇_d − Λe − Λ_I ξ, η̈_r = η̈_d − Λė − Λ_I e."""
    eta_dot = J @ nu
    e = eta - ref.eta
    e[3:] = wrap_angle(e[3:])
    e_dot = eta_dot - ref.eta_dot
    ix = np.zeros(6) if lam_i is None else np.asarray(lam_i) * np.asarray(xi)
    ie = np.zeros(6) if lam_i is None else np.asarray(lam_i) * e
    return SlidingState(
        e=e,
        e_dot=e_dot,
        s=e_dot + lam * e + ix,
        eta_dot=eta_dot,
        eta_r_dot=ref.eta_dot - lam * e - ix,
        eta_r_ddot=ref.eta_ddot - lam * e_dot - ie,
    )


def tau_cont(terms: EarthFrameTerms, st: SlidingState, damp_reference: bool = False) -> np.ndarray:
    """Model-based part τ_cont = M_0η η̈_r + C_0η η̇_r + D_0η η̇ + g_0η (eq. 15).

    With ``damp_reference`` the damping acts on η̇_r instead (D_0η η̇_r): the closed loop then keeps
    the vehicle's damping, M_0η ṡ + (C_0η + D_0η) s = τ_dis + δ (docs/control.md, "The damping term").
    """
    damped = st.eta_r_dot if damp_reference else st.eta_dot
    return terms.M @ st.eta_r_ddot + terms.C @ st.eta_r_dot + terms.D @ damped + terms.g


def lyapunov(terms: EarthFrameTerms, s: np.ndarray, rho_tilde=None, adapt_gain_inv=None) -> float:
    """V = ½ sᵀ M_0η s + ½ Σ c_i ρ̃_i² (eq. 22; eq. 11 when ρ̃ is omitted)."""
    v = 0.5 * float(s @ terms.M @ s)
    if rho_tilde is not None:
        v += 0.5 * float(np.sum(np.asarray(adapt_gain_inv) * np.asarray(rho_tilde) ** 2))
    return v


@dataclass(frozen=True)
class ControlOutput:
    """What a controller returns each tick.

    Attributes
    ----------
    tau_v : (6,) array
        Body wrench demand τ_v = Jᵀ τ [N, N·m] (eq. 7 inverted) for the allocator.
    tau : (6,) array
        The same demand in the earth frame.
    s : (6,) array
        Sliding variable (or the PID's equivalent ė + Λe) for telemetry.
    rho : (3,) array or None
        Adaptive estimates ρ̂ after this tick's update (None for non-adaptive controllers).
    """

    tau_v: np.ndarray
    tau: np.ndarray | None
    s: np.ndarray
    rho: np.ndarray | None = None
