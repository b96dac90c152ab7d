"""Thruster fault isolation from the rigid-body residual: which thruster pushes the wrong way.

A thruster whose ESC reports nothing wrong can still deliver (1 + δ_i) times its commanded thrust:
δ = 0 healthy, −1 dead, −2 reversed (a propeller mounted backwards). Writing the model of
:mod:`rov_hil.model` (paper eq. 1) with the thrust the vehicle really gets,

    M ν̇ + C(ν)ν + D(ν)ν + g(η) = B u + Σ_i δ_i B_i u_i − d,

the *residual* of the commanded thrust is linear in δ and in a slowly varying disturbance w = −d:

    r = M ν̇ − (B u − C(ν)ν − D(ν)ν − g(η)) = Σ_i δ_i B_i u_i + w.                     (R1)

ν̇ is never differentiated: both sides go through the same first-order filter F(s) = 1/(T_f s + 1),
for which F[ν̇] = (ν − F[ν]) / T_f (the filtered linear parametric model of on-line parameter
estimation, Ioannou & Sun 1996, *Robust Adaptive Control*, ch. 4), and u first through the thrusters' own lag. Over a window with exponential
forgetting λ = exp(−dt / ``window_s``), least squares of the filtered (R1) in δ and a constant w,
weighted by W (:func:`residual_weights`), has normal equations built from Φ_i = B_i u_f,i alone. As
Bᵀ W B =: G is constant, they need only these running sums (Σ means Σ_k λ^(K−k) dt):

    s = Σ 1,  ū = Σ u_f,  r̄ = Σ r_f,  P = Σ u_f u_fᵀ,  q = Σ u_f ∘ (Bᵀ W r_f)             (R2)

and w eliminated in closed form (it centres the regressors on their window means) leaves

    ((P − ū ūᵀ / s) ∘ G + μ I) δ̂ = q − ū ∘ (Bᵀ W r̄) / s                                 (R3)

an n×n system. μ (``prior``) is a ridge toward δ = 0, so a quiet vehicle, which tells nothing
about its thrusters, reads healthy. A thruster is *reversed* when δ̂_i stays below
``reversed_below`` (−1.5: half way between dead and reversed) for ``confirm_s``, decided from one
memory (``window_s``) after a (re)start on, when the filters and the estimate have settled;
:class:`ThrusterIsolation` then reports it and the core fails it, exactly as a failure its ESC
reported (the allocator drops it). A per-tick cost: the filters on floats, one n×n outer product
and one n×n solve; where numba imports, all of it but the bookkeeping runs compiled
(:mod:`rov_hil.allocation.isolation_kernels`), the code here its oracle and fallback.
"""

from __future__ import annotations

import math
from typing import Any
from dataclasses import dataclass

import numpy as np

from rov_hil.control.body_form import NominalTerms
from rov_hil.jit import kernels


def _load_kernels():
    """The compiled kernels of this module (:mod:`rov_hil.allocation.isolation_kernels`), imported when first built (numba)."""
    from rov_hil.allocation import isolation_kernels  # noqa: PLC0415

    return isolation_kernels


@dataclass(frozen=True)
class IsolationSettings:
    """``[control.isolation]`` of the vehicle: the reversed-thruster check.

    Attributes
    ----------
    enabled : bool
        Run the check (off: the core does not build it, and no tick pays for it).
    filter_s : float
        [s] T_f of the regressor filter F(s) = 1/(T_f s + 1).
    window_s : float
        [s] memory of the least squares, λ = exp(−dt / window_s).
    prior : float
        [N²·s] μ, the ridge toward δ = 0 of eq. R3 (evidence below it reads healthy).
    reversed_below : float
        [-] δ̂_i below this is a reversed thruster (−2 reversed, −1 dead, 0 healthy).
    confirm_s : float
        [s] δ̂_i must stay below ``reversed_below`` this long.
    solve_s : float
        [s] eq. R3 is solved this often (the sums of eq. R2 grow every tick); at least once a tick.
    """

    enabled: bool = True
    filter_s: float = 0.05
    window_s: float = 0.5
    prior: float = 2.0
    reversed_below: float = -1.5
    confirm_s: float = 0.05
    solve_s: float = 0.025

    @classmethod
    def from_section(cls, s) -> "IsolationSettings":
        """Read and check ``[control.isolation]`` (a :class:`rov_hil.config.Section`; absent: defaults)."""
        d = cls()
        out = cls(
            enabled=s.boolean("enabled", d.enabled),
            filter_s=s.number("filter_s", d.filter_s, lo=0.0, hi=2.0, strict_lo=True),
            window_s=s.number("window_s", d.window_s, lo=0.0, hi=60.0, strict_lo=True),
            prior=s.number("prior", d.prior, lo=0.0, strict_lo=True),
            reversed_below=s.number("reversed_below", d.reversed_below, lo=-3.0, hi=-1.0),
            confirm_s=s.number("confirm_s", d.confirm_s, lo=0.0, hi=10.0),
            solve_s=s.number("solve_s", d.solve_s, lo=0.0, hi=1.0),
        )
        s.check_keys()
        return out


def residual_weights(B: np.ndarray) -> np.ndarray:
    """W of eq. R2: 1 on the forces, 1/ℓ² on the moments, ℓ the thrusters' mean lever arm [m].

    Moments are forces times ℓ, so the three moment rows weigh as much as the force rows.
    """
    B = np.asarray(B, dtype=float)
    lever = float(np.mean(np.linalg.norm(B[3:], axis=0) / np.maximum(np.linalg.norm(B[:3], axis=0), 1e-12)))
    lever = lever if lever > 1e-6 else 1.0
    return np.array([1.0, 1.0, 1.0, 1.0 / lever**2, 1.0 / lever**2, 1.0 / lever**2])


def model_forces(nom: NominalTerms, eta, nu) -> list:
    """C(ν)ν + D(ν)ν + g(η) of the nominal model on floats (Fossen 2021 eq. 3.46 by m2c, 6.43, 4.6).

    The forces the model accounts for besides the thrust; :meth:`rov_hil.model.VehicleModel.body_wrench`
    with ν̇ = 0 is the matrix route (held equal in the tests).
    """
    _, _, _, phi, theta, _ = eta
    u, v, w, p, q, r = nu
    cphi, sphi, cth, sth = math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta)
    a1x, a1y, a1z, a2x, a2y, a2z = [m0 * u + m1 * v + m2 * w + m3 * p + m4 * q + m5 * r
                                    for m0, m1, m2, m3, m4, m5 in nom.Msym]
    Cn = (  # m2c: C ν = [−a1 × ν2 ; −a1 × ν1 − a2 × ν2], a = M ν
        a1z * q - a1y * r, a1x * r - a1z * p, a1y * p - a1x * q,
        a1z * v - a1y * w + a2z * q - a2y * r, a1x * w - a1z * u + a2x * r - a2z * p,
        a1y * u - a1x * v + a2y * p - a2x * q,
    )
    wb, mx, my, mz = nom.wb, nom.mx, nom.my, nom.mz
    g = (wb * sth, -wb * cth * sphi, -wb * cth * cphi,
         -my * cth * cphi + mz * cth * sphi, mz * sth + mx * cth * cphi, -mx * cth * sphi - my * sth)
    return [c + (dl + dq * abs(x)) * x + gi for c, dl, dq, x, gi in zip(Cn, nom.d_lin, nom.d_quad, nu, g)]


def solve_gains(G, s: float, ubar, rbar, P, q, BtW, prior: float) -> np.ndarray:
    """δ̂ of eq. R3 from the sums of eq. R2: the per-thruster gain errors (0 healthy, −2 reversed)."""
    S = (P - np.outer(ubar, ubar) / s) * G  # the Schur complement of w: regressors centred
    S[np.diag_indices_from(S)] += prior
    return np.linalg.solve(S, q - ubar * (BtW @ rbar) / s)


@dataclass
class IsolationState:
    """The filters of eq. R1 (floats) and the running sums of eq. R2."""

    u_lag: list  # [N] the commanded thrust through the thrusters' lag
    u_f: list  # [N] F[u_lag]
    nu_f: list  # F[ν]
    h_f: list  # F[B u − C ν − D ν − g]
    sums: np.ndarray  # eq. R2 packed: s, ū (n), r̄ (6), q (n), P (n×n, by rows)
    below_s: np.ndarray  # [s] how long each δ̂_i has been below the threshold
    gains: np.ndarray  # the newest δ̂
    started: bool = False
    since_solve_s: float = 0.0  # [s] since eq. R3 was last solved
    age_s: float = 0.0  # [s] since the (re)start

    @classmethod
    def zero(cls, n: int) -> "IsolationState":
        return cls([0.0] * n, [0.0] * n, [0.0] * 6, [0.0] * 6, np.zeros(1 + 2 * n + 6 + n * n), np.zeros(n),
                   np.zeros(n))

    def unpack(self, n: int) -> tuple:
        """The sums of eq. R2: s, ū, r̄, P, q."""
        z = self.sums
        return float(z[0]), z[1:1 + n], z[1 + n:7 + n], z[7 + 2 * n:].reshape(n, n), z[7 + n:7 + 2 * n]


class ThrusterIsolation:
    """The reversed-thruster check of one vehicle, ticked by the control core.

    Parameters
    ----------
    settings : IsolationSettings
    model : rov_hil.model.VehicleModel
        The nominal model (the controller's).
    B : (6, n) array
        Thruster effectiveness.
    lag_s : float
        [s] the thrusters' first-order time constant (0: none).
    """

    def __init__(self, settings: IsolationSettings, model, B, lag_s: float = 0.0):
        self.settings = settings
        self.nom = NominalTerms.from_model(model)
        self.B = np.asarray(B, dtype=float)
        self.n = self.B.shape[1]
        W = residual_weights(self.B)
        self._BtW = self.B.T * W  # (n, 6): Bᵀ W
        self._G = self._BtW @ self.B  # (n, n): Bᵀ W B
        self._M = np.asarray(model.M, dtype=float)
        self.lag_s = float(lag_s)
        self.state = IsolationState.zero(self.n)
        self._z = np.zeros_like(self.state.sums)  # one tick's terms of eq. R2, written in place
        self._z[0] = 1.0
        self.isolated: tuple[int, ...] = ()  # thrusters found reversed, in the order found
        # the compiled tick of eq. R1-R2 (rov_hil.allocation.isolation_kernels), or None
        k = kernels(_load_kernels)
        self._kernel: Any = None if k is None else (k.iso_tick, k.pack_nominal(self.nom), np.ascontiguousarray(self.B),
                                               np.ascontiguousarray(self._M), np.ascontiguousarray(self._BtW))
        self._decide: Any = None if k is None else k.iso_decide
        self._filt = np.zeros(2 * self.n + 12)  # the compiled tick's filter states (isolation_kernels)
        if k is not None:  # numba loads a kernel on its first call: here, not on a tick
            kernel: Any = self._kernel
            tick, c, Bc, M, BtW = kernel
            tick(c, Bc, M, BtW, self.state.sums.copy(), self._filt.copy(), False, np.zeros(6), np.zeros(6),
                 np.zeros(self.n), 0.005, 0.5, 0.5, 0.1, 0.9)
            sums = self.state.sums.copy()
            sums[0] = 1.0  # a window's weight (zero at a start, which the update never solves at)
            k.iso_decide(self._G, sums, BtW, 1.0, np.ones(self.n, dtype=bool),
                         np.zeros(self.n), 0.025, -1.5, 0.05)
        self.lowest = (0.0, -1)  # the lowest δ̂ of a thruster in use so far, and its thruster (the margin)

    @property
    def failed_mask(self) -> int:
        """Bit i set: thruster i found reversed."""
        return sum(1 << i for i in self.isolated)

    def report(self) -> dict:
        """For a run's summary: the thrusters isolated, the lowest δ̂ seen in use, the threshold."""
        return {"isolated": list(self.isolated), "lowest_gain": round(self.lowest[0], 4),
                "lowest_thruster": self.lowest[1], "reversed_below": self.settings.reversed_below}

    def reset(self) -> None:
        """Forget the evidence (after a change of the thrusters in use, or a stretch without feedback)."""
        self.state = IsolationState.zero(self.n)

    def _known(self, eta, nu, u) -> list:
        """B u − C(ν)ν − D(ν)ν − g(η) on floats."""
        n = model_forces(self.nom, eta, nu)
        return [bu - ni for bu, ni in zip((self.B @ np.asarray(u)).tolist(), n)]

    def _tick(self, dt: float, eta, nu, u) -> None:
        """The filters of eq. R1 and the sums of eq. R2 for one tick (floats and numpy)."""
        cfg, st = self.settings, self.state
        eta = eta.tolist() if isinstance(eta, np.ndarray) else list(eta)
        nu = nu.tolist() if isinstance(nu, np.ndarray) else list(nu)
        u = u.tolist() if isinstance(u, np.ndarray) else list(u)
        if not st.started:  # the filters start where the vehicle is, not at zero
            st.u_lag, st.u_f, st.nu_f = list(u), list(u), list(nu)
            st.h_f = self._known(eta, nu, u)
            st.started = True
        a_lag = 1.0 if self.lag_s <= 0.0 else 1.0 - math.exp(-dt / self.lag_s)
        a = 1.0 - math.exp(-dt / cfg.filter_s)
        st.u_lag = [x + a_lag * (c - x) for x, c in zip(st.u_lag, u)]
        # the filters of eq. R1, all alike: F[u], F[ν], F[B u − C ν − D ν − g]
        st.u_f = [x + a * (c - x) for x, c in zip(st.u_f, st.u_lag)]
        st.nu_f = [x + a * (c - x) for x, c in zip(st.nu_f, nu)]
        st.h_f = [x + a * (c - x) for x, c in zip(st.h_f, self._known(eta, nu, st.u_lag))]
        dn = [(c - x) / cfg.filter_s for x, c in zip(st.nu_f, nu)]  # F[ν̇] = (ν − F[ν]) / T_f
        r_f = self._M @ np.asarray(dn) - np.asarray(st.h_f)
        uf = np.array(st.u_f)
        n, z = self.n, self._z
        z[1:1 + n] = uf
        z[1 + n:7 + n] = r_f
        z[7 + n:7 + 2 * n] = uf * (self._BtW @ r_f)
        z[7 + 2 * n:] = np.outer(uf, uf).ravel()
        st.sums *= math.exp(-dt / cfg.window_s)  # eq. R2: each sum ← λ sum + dt (new term)
        st.sums += dt * z

    def _tick_compiled(self, dt: float, eta, nu, u) -> None:
        """:meth:`_tick` by :func:`rov_hil.allocation.isolation_kernels.iso_tick` (the same steps, compiled).

        The filter states live packed in ``self._filt`` here (the state's lists are the readable
        route's); the sums are the state's, as there."""
        cfg, st = self.settings, self.state
        tick, c, B, M, BtW = self._kernel
        a_lag = 1.0 if self.lag_s <= 0.0 else 1.0 - math.exp(-dt / self.lag_s)
        a = 1.0 - math.exp(-dt / cfg.filter_s)
        tick(c, B, M, BtW, st.sums, self._filt, st.started, np.asarray(eta, dtype=float), np.asarray(nu, dtype=float),
             np.asarray(u, dtype=float), float(dt), a_lag, a, float(cfg.filter_s), math.exp(-dt / cfg.window_s))
        st.started = True

    def update(self, dt: float, eta, nu, u, healthy) -> int | None:
        """One tick: ``u`` [N] the thrust commanded this tick, ``healthy`` the thrusters in use.

        Returns the thruster newly found reversed, or None.
        """
        cfg, st = self.settings, self.state
        if self._kernel is not None:
            self._tick_compiled(dt, eta, nu, u)
        else:
            self._tick(dt, eta, nu, u)
        st.since_solve_s += dt
        st.age_s += dt
        if st.since_solve_s < cfg.solve_s - 1e-9 or st.age_s < cfg.window_s:
            return None  # nothing decided within one memory of a (re)start: the filters' transient
        period, st.since_solve_s = st.since_solve_s, 0.0
        in_use = np.asarray(healthy, dtype=bool).copy()
        in_use[list(self.isolated)] = False  # found already (the allocator may have refused to drop it)
        if self._kernel is not None:  # the same solve and decision compiled (isolation_kernels.iso_decide)
            st.gains, st.below_s, j, k = self._decide(self._G, st.sums, self._kernel[4], float(cfg.prior), in_use,
                                                      st.below_s, float(period), float(cfg.reversed_below),
                                                      float(cfg.confirm_s))
            if j >= 0 and st.gains[j] < self.lowest[0]:
                self.lowest = (float(st.gains[j]), int(j))
            if k < 0:
                return None
            k = int(k)
        else:
            s, ubar, rbar, P, q = st.unpack(self.n)
            st.gains = solve_gains(self._G, s, ubar, rbar, P, q, self._BtW, cfg.prior)
            if in_use.any():
                j = int(np.flatnonzero(in_use)[np.argmin(st.gains[in_use])])
                if st.gains[j] < self.lowest[0]:
                    self.lowest = (float(st.gains[j]), j)
            below = (st.gains < cfg.reversed_below) & in_use
            st.below_s = np.where(below, st.below_s + period, 0.0)
            ready = np.flatnonzero(st.below_s >= cfg.confirm_s - 1e-12)
            if ready.size == 0:
                return None
            k = int(ready[np.argmin(st.gains[ready])])
        self.isolated = (*self.isolated, k)
        return k
