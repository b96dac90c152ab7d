"""Thrust allocator: split a body wrench over the healthy thrusters within their limits.

Unconstrained solution (Hoang & Kreuzer eq. 28, weighted): u = W⁻¹Bᵀ(B W⁻¹ Bᵀ)⁻¹ τ_v.

Saturation never bends the wrench direction. The axes are split into priority groups (default:
depth and attitude first, then the horizontal axes); group k's share u_k = B⁺ τ_k is scaled by the
largest α_k ∈ [0, 1] that keeps Σ_{j≤k} α_j u_j inside the thrust box. Within a group the wrench
keeps its direction exactly; what is left out is reported as ``unallocated`` for anti-windup
(PX4 ``control_allocator`` reports the same).

The pseudo-inverse is precomputed and recomputed only when the set of healthy thrusters changes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rov_hil.errors import ConfigError


@dataclass(frozen=True)
class AllocationResult:
    """One allocation.

    Attributes
    ----------
    u : (n,) array
        Thrust per thruster [N], within [f_min, f_max]; 0 for masked thrusters.
    tau_achieved : (6,) array
        B u, the wrench the thrusters produce [N, N·m].
    unallocated : (6,) array
        τ_v − B u [N, N·m].
    saturated : bool
        True if any group had to be scaled down (α < 1).
    scale : tuple of float
        α per priority group.
    """

    u: np.ndarray
    tau_achieved: np.ndarray
    unallocated: np.ndarray
    saturated: bool
    scale: tuple


class Allocator:
    """Weighted pseudo-inverse allocation with direction-preserving group desaturation.

    Parameters
    ----------
    B : (6, n) array
        Effectiveness matrix (:func:`~rov_hil.allocation.effectiveness.effectiveness_matrix`).
    f_min, f_max : (n,) arrays
        Thrust limits [N]; f_min ≤ 0 ≤ f_max (asymmetric allowed).
    weights : (n,) array, optional
        W diagonal; a larger weight uses that thruster less.
    priority_groups : sequence of sequences of axis indices
        Axis groups in priority order; must cover 0..5 exactly once.
    """

    def __init__(self, B, f_min, f_max, weights=None, priority_groups=((0, 1, 2, 3, 4, 5),)):
        self.B = np.asarray(B, dtype=float)
        n = self.B.shape[1]
        self.f_min = np.asarray(f_min, dtype=float).copy()
        self.f_max = np.asarray(f_max, dtype=float).copy()
        if self.f_min.shape != (n,) or self.f_max.shape != (n,) or np.any(self.f_min > 0) or np.any(self.f_max < 0):
            raise ConfigError(f"thrust limits must be (n,) arrays with f_min ≤ 0 ≤ f_max, got {self.f_min}, {self.f_max}")
        self.weights = np.ones(n) if weights is None else np.asarray(weights, dtype=float)
        flat = sorted(i for g in priority_groups for i in g)
        if flat != list(range(6)):
            raise ConfigError(f"priority_groups must cover axes 0..5 exactly once, got {priority_groups!r}")
        self._groups = [np.array(g, dtype=int) for g in priority_groups]
        self._groups_l = [g.tolist() for g in self._groups]
        self._mask = np.ones(n, dtype=bool)
        self._set_pinv(self._solve(self._mask))

    def _set_pinv(self, P: np.ndarray) -> None:
        self._pinv = P
        # per priority group, the pinv columns of its axes as float rows (hot-path form)
        self._pinv_groups = [P[:, g].T.tolist() for g in self._groups]  # per group: its columns
        self._pinv_rows = P.tolist()
        self._ones = tuple(1.0 for _ in self._groups)
        self._lo = np.where(self._mask, self.f_min, 0.0).tolist()
        self._hi = np.where(self._mask, self.f_max, 0.0).tolist()

    @property
    def n(self) -> int:
        return self.B.shape[1]

    @property
    def healthy(self) -> np.ndarray:
        """Copy of the healthy-thruster mask."""
        return self._mask.copy()

    @property
    def pinv(self) -> np.ndarray:
        """The current (n×6) weighted pseudo-inverse (zero rows for masked thrusters)."""
        return self._pinv

    def _solve(self, mask: np.ndarray) -> np.ndarray:
        Bh = self.B[:, mask]
        if np.linalg.matrix_rank(Bh) < 6:
            raise ConfigError(
                f"thrusters {np.flatnonzero(mask).tolist()} leave B with rank {np.linalg.matrix_rank(Bh)} < 6"
            )
        Wi = np.diag(1.0 / self.weights[mask])
        P = np.zeros((self.n, 6))
        P[mask] = Wi @ Bh.T @ np.linalg.inv(Bh @ Wi @ Bh.T)  # u = W⁻¹Bᵀ(BW⁻¹Bᵀ)⁻¹τ
        return P

    def set_healthy(self, mask) -> bool:
        """Set the healthy-thruster mask; re-solve only if it changed.

        Returns True if the mask changed. Raises :class:`ConfigError` (and keeps the old mask) if the
        remaining thrusters cannot produce all six axes.
        """
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != (self.n,):
            raise ConfigError(f"healthy mask must have {self.n} entries, got {mask.shape}")
        if np.array_equal(mask, self._mask):
            return False
        P = self._solve(mask)
        self._mask = mask.copy()
        self._set_pinv(P)
        return True

    @staticmethod
    def _max_scale(base, du, lo, hi) -> float:
        """Largest α ∈ [0, 1] with lo ≤ base + α du ≤ hi, for base inside the box (float lists)."""
        alpha = 1.0
        for b, d, l, h in zip(base, du, lo, hi):
            if d > 1e-12:
                a = (h - b) / d
            elif d < -1e-12:
                a = (l - b) / d
            else:
                continue
            if a < alpha:
                alpha = a
        return alpha if alpha > 0.0 else 0.0

    def allocate(self, tau_v) -> AllocationResult:
        """Allocate the body wrench τ_v [N, N·m] to thrust per thruster [N]."""
        tau = tau_v.tolist() if isinstance(tau_v, np.ndarray) else [float(x) for x in tau_v]
        if len(tau) != 6 or not all(map(math.isfinite, tau)):
            raise ValueError(f"tau_v must be 6 finite numbers, got {tau_v!r}")
        lo, hi = self._lo, self._hi
        # fast path: the unconstrained solution u = B⁺τ, accepted when it is inside the box
        u = [a0 * tau[0] + a1 * tau[1] + a2 * tau[2] + a3 * tau[3] + a4 * tau[4] + a5 * tau[5]
             for a0, a1, a2, a3, a4, a5 in self._pinv_rows]
        if all(l <= x <= h for x, l, h in zip(u, lo, hi)):
            ua = np.array(u)
            achieved = self.B @ ua
            return AllocationResult(ua, achieved, np.array(tau) - achieved, False, self._ones)
        u = [0.0] * self.n
        scales = []
        for g, cols in zip(self._groups_l, self._pinv_groups):
            du = None
            for j, col in zip(g, cols):  # u_k = B⁺ τ_k, column by column
                tj = tau[j]
                du = [c * tj for c in col] if du is None else [d + c * tj for d, c in zip(du, col)]
            assert du is not None  # every group has a column
            a = self._max_scale(u, du, lo, hi)
            scales.append(a)
            u = [ui + a * di for ui, di in zip(u, du)]
        u = [min(max(ui, l), h) for ui, l, h in zip(u, lo, hi)]  # rounding guard only
        ua = np.array(u)
        achieved = self.B @ ua
        return AllocationResult(ua, achieved, np.array(tau) - achieved, any(a < 1.0 - 1e-9 for a in scales),
                                tuple(scales))
