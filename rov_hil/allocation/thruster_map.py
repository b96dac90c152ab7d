"""Static force ↔ command map of one thruster type, and the command encodings.

The map is a measured table PWM [µs] → thrust [N] (Blue Robotics T200 at 16 V by default), with the
dead band (zero thrust around 1500 µs) and asymmetric forward/reverse limits it contains. All
encodings are linear in the pulse width::

    normalized = (pwm − 1500) / 400          # −1..1, 0 = neutral
    int14      = round(normalized · 8191)    # DroneCAN esc.RawCommand, −8191..8191
    pwm        = 1500 + 400 · normalized     # 1100..1900 µs

Dead-band compensation: a non-zero force maps to the first pulse width *outside* the dead band that
produces it, so small demands are not lost in the dead band; zero force maps to exactly neutral.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from rov_hil.errors import ConfigError
from rov_hil.jit import kernels

PWM_NEUTRAL_US = 1500.0
PWM_HALF_RANGE_US = 400.0
INT14_MAX = 8191
KGF_TO_N = 9.80665


def clip_unit(x):
    """x limited to [−1, 1] element-wise, NaN kept: ``np.clip(x, -1, 1)``, as two ufuncs (np.clip's
    dispatch costs several times more on the eight values of a tick)."""
    return np.minimum(np.maximum(x, -1.0), 1.0)


def normalized_to_pwm(x):
    """normalized −1..1 → PWM µs (1100..1900)."""
    return PWM_NEUTRAL_US + PWM_HALF_RANGE_US * clip_unit(x)


def pwm_to_normalized(pwm):
    """PWM µs → normalized −1..1 (clipped)."""
    return clip_unit((np.asarray(pwm, dtype=float) - PWM_NEUTRAL_US) / PWM_HALF_RANGE_US)


def normalized_to_int14(x) -> np.ndarray:
    """normalized −1..1 → DroneCAN RawCommand int14 −8191..8191 (round half away from zero)."""
    x = np.clip(np.asarray(x, dtype=float), -1.0, 1.0) * INT14_MAX
    return (np.sign(x) * np.floor(np.abs(x) + 0.5)).astype(np.int64)


def int14_to_normalized(cmd) -> np.ndarray:
    """DroneCAN RawCommand int14 → normalized (values beyond ±8191 are clipped)."""
    return np.clip(np.asarray(cmd, dtype=float), -INT14_MAX, INT14_MAX) / INT14_MAX


def _load_kernels():
    """The compiled kernels of this module (:mod:`rov_hil.allocation.thruster_map_kernels`), imported when first built (numba)."""
    from rov_hil.allocation import thruster_map_kernels  # noqa: PLC0415

    return thruster_map_kernels


@dataclass(frozen=True)
class ThrusterMap:
    """Monotone PWM ↔ force map of one thruster type.

    Attributes
    ----------
    pwm : (n,) array
        Pulse widths [µs], strictly increasing.
    force : (n,) array
        Thrust [N] at each pulse width, non-decreasing, ≤ 0 below neutral and ≥ 0 above.
    scale : float
        Multiplier on the tabulated thrust (e.g. λ² for a geometrically scaled vehicle).
    """

    pwm: np.ndarray
    force: np.ndarray
    name: str = "thruster"
    # the inverse map's monotone branches, derived in __post_init__
    _fwd_f: np.ndarray = field(init=False, repr=False, compare=False)
    _fwd_p: np.ndarray = field(init=False, repr=False, compare=False)
    _rev_f: np.ndarray = field(init=False, repr=False, compare=False)
    _rev_p: np.ndarray = field(init=False, repr=False, compare=False)
    _inv_f: np.ndarray = field(init=False, repr=False, compare=False)
    _inv_p: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        if self.pwm.ndim != 1 or self.pwm.shape != self.force.shape or self.pwm.size < 4:
            raise ConfigError(f"thruster map {self.name!r}: pwm and force must be equal 1-D arrays of ≥ 4 points")
        if np.any(np.diff(self.pwm) <= 0):
            raise ConfigError(f"thruster map {self.name!r}: pwm must be strictly increasing")
        if np.any(np.diff(self.force) < 0):
            raise ConfigError(f"thruster map {self.name!r}: force must be non-decreasing in pwm")
        # The two monotone branches used for the inverse map (dead band excluded).
        pos = self.force > 0
        neg = self.force < 0
        if not pos.any() or not neg.any():
            raise ConfigError(f"thruster map {self.name!r}: needs forward and reverse thrust")
        i_fwd0 = int(np.argmax(pos)) - 1  # last zero before forward thrust starts
        i_rev0 = int(np.nonzero(neg)[0][-1]) + 1  # first zero after reverse thrust ends
        object.__setattr__(self, "_fwd_f", self.force[i_fwd0:])
        object.__setattr__(self, "_fwd_p", self.pwm[i_fwd0:])
        object.__setattr__(self, "_rev_f", self.force[: i_rev0 + 1])
        object.__setattr__(self, "_rev_p", self.pwm[: i_rev0 + 1])
        # one monotone table for the inverse map: reverse branch, then forward branch (f = 0 is
        # handled separately, so the duplicate 0 at the junction never matters)
        object.__setattr__(self, "_inv_f", np.concatenate([self._rev_f, self._fwd_f]))
        object.__setattr__(self, "_inv_p", np.concatenate([self._rev_p, self._fwd_p]))

    @property
    def max_forward(self) -> float:
        """Largest forward thrust [N]."""
        return float(self.force[-1])

    @property
    def max_reverse(self) -> float:
        """Largest reverse thrust as a negative number [N]."""
        return float(self.force[0])

    @property
    def dead_band_us(self) -> tuple[float, float]:
        """Pulse-width interval [µs] that produces no thrust."""
        return float(self._rev_p[-1]), float(self._fwd_p[0])

    def scaled(self, factor: float) -> "ThrusterMap":
        """The same map with thrust multiplied by ``factor`` (> 0)."""
        if not factor > 0:
            raise ConfigError(f"thruster map scale must be > 0, got {factor}")
        return ThrusterMap(self.pwm.copy(), self.force * factor, name=f"{self.name}×{factor:g}")

    # --- maps -------------------------------------------------------------------------------
    def pwm_to_force(self, pwm) -> np.ndarray:
        """Thrust [N] a pulse width produces (linear interpolation; clipped to the table)."""
        return np.interp(pwm, self.pwm, self.force)

    def force_to_pwm(self, force) -> np.ndarray:
        """Pulse width [µs] that produces ``force`` (dead-band compensated; saturates at the limits)."""
        f = np.asarray(force, dtype=float)
        p = np.interp(f, self._inv_f, self._inv_p)
        return np.where(f == 0.0, PWM_NEUTRAL_US, p)

    def force_to_normalized(self, force) -> np.ndarray:
        """Force [N] → normalized command −1..1.

        A 1-D float array goes through :func:`rov_hil.allocation.thruster_map_kernels.force_to_normalized`
        where numba imports (the same steps compiled; the control core calls this every tick).
        """
        k = self._kernels()
        if k is not None and isinstance(force, np.ndarray) and force.ndim == 1 and force.dtype == np.float64:
            return k.force_to_normalized(force, self._inv_f, self._inv_p)
        return pwm_to_normalized(self.force_to_pwm(force))

    def normalized_to_force(self, x) -> np.ndarray:
        """Normalized command −1..1 → thrust [N] (compiled for a 1-D float array, as above)."""
        k = self._kernels()
        if k is not None and isinstance(x, np.ndarray) and x.ndim == 1 and x.dtype == np.float64:
            return k.normalized_to_force(x, self.__dict__["_pwm_c"], self.__dict__["_force_c"])  # set by _kernels
        return self.pwm_to_force(normalized_to_pwm(x))

    def _kernels(self):
        """The compiled maps, looked up on first use (a map built only to encode commands, as in the
        drivers, never imports numba); None where they are unavailable or switched off."""
        k = self.__dict__.get("_k", False)
        if k is False:
            k = kernels(_load_kernels)
            object.__setattr__(self, "_k", k)
            object.__setattr__(self, "_pwm_c", np.ascontiguousarray(self.pwm, dtype=float))
            object.__setattr__(self, "_force_c", np.ascontiguousarray(self.force, dtype=float))
            if k is not None:  # numba loads a kernel on its first call: here, not on a tick
                k.force_to_normalized(np.zeros(8), self._inv_f, self._inv_p)
                k.normalized_to_force(np.zeros(8), self.__dict__["_pwm_c"], self.__dict__["_force_c"])
        return k


def load_thruster_table(path: str | Path | None = None, name: str = "t200_16v") -> ThrusterMap:
    """Load a CSV table with columns ``pwm_us`` and ``force_kgf`` (``#`` comment lines allowed).

    Without ``path`` the packaged T200 16 V table is used. Small non-monotone wiggles of the measured
    data are removed with a running maximum (thrust never decreases with pulse width).
    """
    if path is None:
        text = resources.files("rov_hil").joinpath("configs", "thrusters", f"{name}.csv").read_text()
    else:
        text = Path(path).read_text()
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    reader = csv.DictReader(lines)
    try:
        rows = [(float(r["pwm_us"]), float(r["force_kgf"])) for r in reader]
    except (KeyError, ValueError) as exc:
        raise ConfigError(f"thruster table {path or name}: needs numeric pwm_us and force_kgf columns ({exc})") from exc
    pwm = np.array([r[0] for r in rows])
    force = np.maximum.accumulate(np.array([r[1] for r in rows]) * KGF_TO_N)
    return ThrusterMap(pwm, force, name=name)
