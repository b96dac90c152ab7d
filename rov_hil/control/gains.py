"""Gain sets of the controllers as dataclasses, read from a vehicle's ``[control.*]`` tables."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from functools import cached_property

import numpy as np

from rov_hil.config import Section
from rov_hil.errors import ConfigError


def _vec6(sec: Section, key: str, positive: bool = True) -> np.ndarray:
    return sec.array(key, (6,), lo=0.0, strict_lo=positive)


#: The velocity the nominal damping multiplies in τ_cont (eq. 15): ``measured`` D_0η η̇ as the paper
#: prints it, ``reference`` D_0η η̇_r (Slotine and Li's form). docs/control.md, "The damping term".
DAMPING_VELOCITIES = ("measured", "reference")


#: [m/s, rad/s] default bound on the integral's share Λ_I,i ξ_i of s (several times what a sea's
#: constant part needs: docs/control.md, "Integral action")
DEFAULT_INTEGRAL_LIMIT = 0.05


def _check_damping(controller: str, value) -> None:
    if value not in DAMPING_VELOCITIES:
        raise ConfigError(f"{controller} damping_velocity must be one of {', '.join(DAMPING_VELOCITIES)}, got {value!r}")


class _DampingChoice:
    """What the sliding-mode gains share: which velocity τ_cont's damping multiplies."""

    damping_velocity: str

    @property
    def damp_reference(self) -> bool:
        """Whether τ_cont's damping acts on η̇_r (``damping_velocity = "reference"``)."""
        return self.damping_velocity == "reference"


@dataclass(frozen=True)
class ASMCGains(_DampingChoice):
    """Gains of the adaptive SMC (Hoang & Kreuzer eq. 10, 17-21, with the bounded adaptation of docs/control.md).

    Attributes
    ----------
    lam : (6,) Λ of s = ė + Λe [1/s]
    k_pd : (6,) K_pd of eq. 20
    sat_slope : (6,) c of eq. 17 per axis
    adapt_gain_inv : (3,) c_i of eq. 21 (dρ̂_i/dt = ±c_i⁻¹ ‖s‖ φ_i)
    rho_initial : (3,) ρ̂ at start and after reset
    rho_max : (3,) projection bound (ρ̂_i ∈ [0, ρ_i,max])
    dead_zone : s_Δ, no growth of ρ̂ while ‖s‖ < s_Δ (≥ 0; 0 = off). Sized above the ‖s‖ the
        estimate's noise alone makes (docs/control.md, "ρ̂ in the long run").
    leakage : σ of the σ-modification −σ(ρ̂ − ρ̂_initial) [1/s] (≥ 0; 0 = off), acting inside the
        dead zone too: ρ̂ settles where the growth ‖s‖φ_i/c_i balances it instead of at ρ_max.
    freeze_when_saturated : no growth of ρ̂ while the allocator saturates (anti-windup)
    adaptation_sign : +1 the corrected law (the erratum in asmc.py), −1 the law as printed
    axis_scale : (6,) weight W_r of the robust term per axis, τ_dis = −(ρ̂·φ) W_r sat(s). The paper
        uses one scalar bound for forces and moments alike (W_r = I); a moment-axis weight of the
        order of the lever arm [m] keeps N and N·m commensurate. Any W_r > 0 keeps the proof: it is
        the bound (9) with δ measured in the W_r-weighted norm.
    damping_velocity : ``measured`` (eq. 15 as printed: D_0η η̇) or ``reference`` (D_0η η̇_r), see
        :data:`DAMPING_VELOCITIES`
    integral : (6,) Λ_I of the integral surface s = ė + Λe + Λ_I ξ, ξ = ∫e dt [1/s²] (≥ 0; zeros = the
        paper's surface, eq. 10). With it the constant part of the disturbance is held by Λ_I ξ
        instead of by a position error (docs/control.md, "Integral action").
    integral_limit : (6,) bound on |Λ_I,i ξ_i| [m/s, rad/s] (≥ 0): how much of s the integral may
        hold, so a long transient cannot wind it up
    """

    lam: np.ndarray
    k_pd: np.ndarray
    sat_slope: np.ndarray
    adapt_gain_inv: np.ndarray
    rho_initial: np.ndarray
    rho_max: np.ndarray
    dead_zone: float = 0.0
    leakage: float = 0.0
    freeze_when_saturated: bool = True
    adaptation_sign: int = +1
    axis_scale: np.ndarray = field(default_factory=lambda: np.ones(6))  # W_r; None given: all ones too
    damping_velocity: str = "measured"
    integral: np.ndarray = field(default_factory=lambda: np.zeros(6))  # Λ_I; zeros: the paper's surface
    integral_limit: np.ndarray = field(default_factory=lambda: np.full(6, DEFAULT_INTEGRAL_LIMIT))

    def __post_init__(self):
        if self.axis_scale is None:
            object.__setattr__(self, "axis_scale", np.ones(6))
        for name in ("integral", "integral_limit"):
            v = np.asarray(getattr(self, name), dtype=float)
            if v.shape != (6,) or not np.all(np.isfinite(v)) or np.any(v < 0):
                raise ConfigError(f"asmc {name} must be 6 finite numbers ≥ 0, got {getattr(self, name)!r}")
            object.__setattr__(self, name, v)
        _check_damping("asmc", self.damping_velocity)
        for name in ("dead_zone", "leakage"):  # the bounded adaptation's terms (also set live, not only from a file)
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ConfigError(f"asmc {name} must be a finite number ≥ 0, got {v!r}")
        if self.adaptation_sign not in (+1, -1):
            raise ConfigError(f"asmc adaptation_sign must be +1 or -1, got {self.adaptation_sign!r}")
        if np.any(self.rho_initial < 0) or np.any(self.rho_initial > self.rho_max):
            raise ConfigError(f"asmc rho_initial {self.rho_initial} must lie in [0, rho_max={self.rho_max}]")

    @cached_property
    def adapt_rate_gain(self) -> tuple[float, float, float]:
        """c_i⁻¹ of eq. 21 as plain floats (the adaptation law runs every tick)."""
        return tuple((1.0 / self.adapt_gain_inv).tolist())

    @cached_property
    def rho_initial_floats(self) -> tuple[float, float, float]:
        """ρ̂_initial as plain floats (the leakage term of eq. 21 runs every tick)."""
        return tuple(self.rho_initial.tolist())

    @cached_property
    def integral_on(self) -> bool:
        """Whether any axis has integral action (none: the paper's surface, computed as before)."""
        return bool(np.any(self.integral > 0.0))

    @cached_property
    def xi_limit(self) -> tuple[float, ...]:
        """|ξ_i| ≤ integral_limit_i / Λ_I,i as plain floats (0 where Λ_I,i = 0: that axis keeps ξ_i = 0)."""
        return tuple(lim / li if li > 0.0 else 0.0 for li, lim in zip(self.integral.tolist(), self.integral_limit.tolist()))

    @classmethod
    def from_section(cls, sec: Section) -> "ASMCGains":
        gains = cls(
            lam=_vec6(sec, "lambda_1_s"),
            k_pd=_vec6(sec, "k_pd", positive=False),
            sat_slope=_vec6(sec, "sat_slope"),
            adapt_gain_inv=sec.array("adapt_gain_inv", (3,), lo=0.0, strict_lo=True),
            rho_initial=sec.array("rho_initial", (3,), lo=0.0),
            rho_max=sec.array("rho_max", (3,), lo=0.0),
            dead_zone=sec.number("dead_zone", 0.0, lo=0.0),
            leakage=sec.number("leakage", 0.0, lo=0.0),
            freeze_when_saturated=sec.boolean("freeze_when_saturated", True),
            axis_scale=sec.array("axis_scale", (6,), default=[1.0] * 6, lo=0.0, strict_lo=True),
            damping_velocity=sec.string("damping_velocity", "measured"),
            integral=sec.array("integral_1_s2", (6,), default=[0.0] * 6, lo=0.0),
            integral_limit=sec.array("integral_limit", (6,), default=[DEFAULT_INTEGRAL_LIMIT] * 6, lo=0.0),
        )
        sec.check_keys()
        return gains

    def with_(self, **kw) -> "ASMCGains":
        """Copy with some fields replaced (validated again)."""
        return replace(self, **kw)


@dataclass(frozen=True)
class SMCGains(_DampingChoice):
    """Gains of the fixed-gain SMC (eq. 15-17): τ = τ_cont − K sat(s).

    ``damping_velocity`` as :class:`ASMCGains`' (:data:`DAMPING_VELOCITIES`).
    """

    lam: np.ndarray
    k: np.ndarray
    sat_slope: np.ndarray
    damping_velocity: str = "measured"

    def __post_init__(self):
        _check_damping("smc", self.damping_velocity)

    @classmethod
    def from_section(cls, sec: Section) -> "SMCGains":
        gains = cls(lam=_vec6(sec, "lambda_1_s"), k=_vec6(sec, "k", positive=False), sat_slope=_vec6(sec, "sat_slope"),
                    damping_velocity=sec.string("damping_velocity", "measured"))
        sec.check_keys()
        return gains


@dataclass(frozen=True)
class PIDGains:
    """Gains of the PID baseline with restoring-force compensation (earth frame)."""

    kp: np.ndarray
    ki: np.ndarray
    kd: np.ndarray
    integral_limit: np.ndarray

    @classmethod
    def from_section(cls, sec: Section) -> "PIDGains":
        gains = cls(
            kp=_vec6(sec, "kp", positive=False),
            ki=_vec6(sec, "ki", positive=False),
            kd=_vec6(sec, "kd", positive=False),
            integral_limit=_vec6(sec, "integral_limit", positive=False),
        )
        sec.check_keys()
        return gains


def gain_names(cls) -> list[str]:
    """Field names of a gain dataclass (for the parameter protocol)."""
    return [f.name for f in fields(cls)]
