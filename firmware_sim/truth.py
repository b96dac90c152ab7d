"""The truth vehicle and sea of one simulated run: perturbed parameters and disturbance per seed.

Read from ``config/sim/<name>.toml`` (see ``config/sim/paper.toml``). The controller's nominal model
comes from the vehicle config unchanged; the plant gets the perturbed copy made here.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from firmware_sim.disturbance import HarmonicDisturbance
from rov_hil.config import Section, find_config, parse_toml
from rov_hil.errors import ConfigError
from rov_hil.model import VehicleParams


@dataclass(frozen=True)
class SimConditions:
    """Model-error and disturbance settings of a simulated run (fractions are relative errors)."""

    name: str
    mass_error: float
    inertia_error: float
    added_mass_error: float
    damping_error: float
    buoyancy_excess: float  # < 0: keep the nominal volume
    cb_offset_error: float
    constant_max: np.ndarray
    amplitude_max: np.ndarray
    frequency_range: tuple[float, float]
    substeps: int
    thruster_time_constant: float
    disturbance_on: bool = True

    @classmethod
    def load(cls, name_or_path: str = "paper") -> "SimConditions":
        label, text = find_config(name_or_path, "sim")
        root = Section(parse_toml(label, text), "", label).check_keys({"truth", "disturbance", "plant"})
        tr, di, pl = root.section("truth"), root.section("disturbance"), root.section("plant")
        fr = di.array("frequency_rad_s", (2,), lo=0.0)
        if fr[0] > fr[1]:
            raise ConfigError(f"{label}: disturbance.frequency_rad_s = {fr.tolist()} must be [low, high]")
        conditions = cls(
            name=str(name_or_path),
            mass_error=tr.number("mass_error", lo=0.0, hi=0.5),
            inertia_error=tr.number("inertia_error", lo=0.0, hi=0.5),
            added_mass_error=tr.number("added_mass_error", lo=0.0, hi=0.5),
            damping_error=tr.number("damping_error", lo=0.0, hi=0.5),
            buoyancy_excess=tr.number("buoyancy_excess", hi=0.2),
            cb_offset_error=tr.number("cb_offset_error_m", lo=0.0, hi=0.05),
            constant_max=di.array("constant_max", (6,), lo=0.0),
            amplitude_max=di.array("amplitude_max", (6,), lo=0.0),
            frequency_range=(float(fr[0]), float(fr[1])),
            substeps=int(pl.number("substeps", 1, lo=1, hi=100)),
            thruster_time_constant=pl.number("thruster_time_constant_s", 0.05, lo=0.0, hi=2.0),
        )
        for sec in (tr, di, pl):
            sec.check_keys()
        return conditions

    def without_disturbance(self) -> "SimConditions":
        return replace(self, disturbance_on=False)


def truth_params(nominal: VehicleParams, cond: SimConditions, rng: np.random.Generator) -> VehicleParams:
    """Perturb the nominal parameters within the configured relative errors (paper §5)."""

    def f(e, size=None):
        return rng.uniform(1.0 - e, 1.0 + e, size=size)

    mass = nominal.mass * f(cond.mass_error)
    k = np.sqrt(f(cond.inertia_error, 3))
    inertia = np.asarray(nominal.inertia, dtype=float) * np.outer(k, k)  # diag(k) I diag(k): stays SPD
    am = np.asarray(nominal.added_mass) * f(cond.added_mass_error, 6)
    dl = np.asarray(nominal.linear_damping) * f(cond.damping_error, 6)
    dq = np.asarray(nominal.quadratic_damping) * f(cond.damping_error, 6)
    r_b = np.asarray(nominal.r_b) + rng.uniform(-cond.cb_offset_error, cond.cb_offset_error, 3)
    volume = nominal.volume
    if cond.buoyancy_excess >= 0:
        volume = mass * (1.0 + cond.buoyancy_excess) / nominal.rho
    return replace(
        nominal, mass=mass, inertia=inertia, added_mass=am, linear_damping=dl, quadratic_damping=dq,
        r_b=r_b, volume=volume, name=f"{nominal.name}-truth",
    )


def make_disturbance(cond: SimConditions, rng: np.random.Generator) -> HarmonicDisturbance:
    """The seed's disturbance (none when switched off)."""
    d = HarmonicDisturbance.random(rng, cond.constant_max, cond.amplitude_max, cond.frequency_range)
    return d if cond.disturbance_on else HarmonicDisturbance.none()
