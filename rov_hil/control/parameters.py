"""The controller gains as a live parameter table (served over MAVLink's parameter protocol).

Names follow ArduPilot's style (≤ 16 characters, upper case): ``ASMC_KPD_X`` is K_pd of the surge
axis, ``ASMC_C0`` the adaptation constant c_0 of eq. 21, and so on. Each entry carries its range;
the operator link refuses values outside it, and an accepted value is applied to the running
controller at once through ``set_gains`` (a new frozen gain set — the controller's state, e.g. ρ̂,
is kept).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from rov_hil.contract.parameters import TunableParameter

AXES = ("X", "Y", "Z", "K", "M", "N")


#: (prefix, gains field, short name, min, max, description) per controller type
TABLES = {
    "asmc": [
        ("lam", "LAM", 0.01, 20.0, "[1/s] Λ of s = ė + Λe (eq. 10)"),
        ("k_pd", "KPD", 0.0, 2000.0, "K_pd of eq. 20"),
        ("sat_slope", "SAT", 0.1, 1000.0, "c of sat(x) = (2/π)atan(cx) (eq. 17)"),
        ("axis_scale", "W", 0.001, 10.0, "robust-term weight W_r per axis"),
        ("adapt_gain_inv", "C", 1e-4, 100.0, "c_i of eq. 21"),
        ("rho_max", "RMAX", 0.0, 1e4, "projection bound ρ_i,max"),
        ("dead_zone", "DZ", 0.0, 1.0, "adaptation dead zone on ‖s‖"),
        ("leakage", "LEAK", 0.0, 10.0, "[1/s] σ-leakage"),
        ("integral", "KI", 0.0, 25.0, "[1/s²] Λ_I of the integral surface s = ė + Λe + Λ_I∫e"),
        ("integral_limit", "ILIM", 0.0, 0.5, "bound on |Λ_I ∫e|"),
    ],
    "smc": [
        ("lam", "LAM", 0.01, 20.0, "[1/s] Λ of s = ė + Λe"),
        ("k", "K", 0.0, 2000.0, "K of eq. 16"),
        ("sat_slope", "SAT", 0.1, 1000.0, "c of eq. 17"),
    ],
    "pid": [
        ("kp", "KP", 0.0, 5000.0, "proportional gain"),
        ("ki", "KI", 0.0, 5000.0, "integral gain"),
        ("kd", "KD", 0.0, 5000.0, "derivative gain"),
        ("integral_limit", "ILIM", 0.0, 1000.0, "clamp on K_i ∫e"),
    ],
}


def _setter(controller, field: str, index: int | None):
    def apply(value: float) -> None:
        g = controller.gains
        if index is None:
            new = replace(g, **{field: float(value)})
        else:
            arr = np.array(getattr(g, field), dtype=float)
            arr[index] = float(value)
            new = replace(g, **{field: arr})
        controller.set_gains(new)

    return apply


def controller_parameters(controller) -> list[TunableParameter]:
    """Every gain of ``controller`` (asmc / smc / pid) as a :class:`TunableParameter`."""
    prefix = controller.name.upper()
    out = []
    for field, short, lo, hi, desc in TABLES[controller.name]:
        value = getattr(controller.gains, field)
        if np.ndim(value) == 0:
            out.append(TunableParameter(f"{prefix}_{short}", float(value), lo, hi, _setter(controller, field, None), desc))
            continue
        names = AXES if len(value) == 6 else tuple(str(i) for i in range(len(value)))
        for i, axis in enumerate(names):
            sep = "_" if len(value) == 6 else ""
            out.append(TunableParameter(f"{prefix}_{short}{sep}{axis}", float(value[i]), lo, hi,
                                        _setter(controller, field, i), f"{desc} [{axis}]"))
    return out
