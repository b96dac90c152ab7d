"""Build a controller by name from a vehicle config (the registry the CLI uses)."""

from __future__ import annotations

from rov_hil.config import VehicleConfig
from rov_hil.control.asmc import ASMC
from rov_hil.control.gains import ASMCGains, PIDGains, SMCGains
from rov_hil.control.pid import PID
from rov_hil.control.smc import SMC
from rov_hil.model import VehicleModel

CONTROLLERS = ("asmc", "smc", "pid")


def make_controller(name: str, vehicle: VehicleConfig, model: VehicleModel | None = None, *,
                    adaptation_sign: int = +1):
    """``asmc`` | ``smc`` | ``pid`` on the vehicle's nominal model with the gains of its config."""
    model = model or VehicleModel(vehicle.params)
    if name == "asmc":
        gains = ASMCGains.from_section(vehicle.section("control.asmc")).with_(adaptation_sign=adaptation_sign)
        return ASMC(model, gains)
    if name == "smc":
        return SMC(model, SMCGains.from_section(vehicle.section("control.smc")))
    if name == "pid":
        return PID(model, PIDGains.from_section(vehicle.section("control.pid")))
    raise ValueError(f"unknown controller {name!r}; choose one of {', '.join(CONTROLLERS)}")
