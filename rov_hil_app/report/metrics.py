"""Metrics of a run's time series (pure functions of column arrays).

Position error is the Euclidean distance of the true position to the reference; yaw error the
wrapped difference. "Reached" means: within the tolerance at that tick and at every later tick.
"""

from __future__ import annotations

import math

import numpy as np

from rov_hil.kinematics import wrap_angle


def position_error(ts: dict) -> np.ndarray:
    """‖p − p_d‖ per tick [m]."""
    return np.sqrt((ts["x"] - ts["x_d"]) ** 2 + (ts["y"] - ts["y_d"]) ** 2 + (ts["z"] - ts["z_d"]) ** 2)


def yaw_error(ts: dict) -> np.ndarray:
    """|wrap(ψ − ψ_d)| per tick [rad]."""
    return np.abs(wrap_angle(ts["psi"] - ts["psi_d"]))


def time_to_reach(t: np.ndarray, ok: np.ndarray) -> float:
    """First time after which ``ok`` holds at every tick (NaN if it never settles)."""
    if not ok[-1]:
        return math.nan
    bad = np.flatnonzero(~ok)
    return float(t[0]) if bad.size == 0 else float(t[bad[-1] + 1])


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if x.size else math.nan


def thrust_columns(ts: dict) -> np.ndarray:
    k = sorted(c for c in ts if c.startswith("u") and c[1:].isdigit())
    k.sort(key=lambda c: int(c[1:]))
    return np.column_stack([ts[c] for c in k])


def summarize(ts: dict, dt: float, pos_tol: float = 0.05, yaw_tol: float = math.radians(1.0),
              settle_from: float = 10.0, rho_max=None) -> dict:
    """The comparison metrics of one run.

    Returns a dict of plain floats: time to reach 5 cm / 1°, RMS error after convergence, peak error
    after ``settle_from``, control effort ∫Σ|u_i|dt [N·s], chattering (total variation of u) [N],
    peak thrust [N], time saturated [s], final and peak ρ̂ and, given the projection bound
    ``rho_max`` (3,), the time each ρ̂_i spent at it [s].
    """
    t = ts["t"]
    ep = position_error(ts)
    ey = yaw_error(ts)
    ok = (ep <= pos_tol) & (ey <= yaw_tol)
    t_reach = time_to_reach(t, ok)
    after = t >= settle_from
    last10 = t >= t[-1] - 10.0
    after15 = t >= 15.0
    u = thrust_columns(ts)
    out = {
        "time_to_reach_s": t_reach,
        "rms_position_after_reach_m": rms(ep[t >= t_reach]) if not math.isnan(t_reach) else math.nan,
        "rms_position_last_10s_m": rms(ep[last10]),
        "rms_position_after_15s_m": rms(ep[after15]),
        "peak_position_error_after_10s_m": float(np.max(ep[after])) if after.any() else math.nan,
        "peak_yaw_error_after_10s_deg": math.degrees(float(np.max(ey[after]))) if after.any() else math.nan,
        "rms_yaw_last_10s_deg": math.degrees(rms(ey[last10])),
        "control_effort_N_s": float(np.sum(np.abs(u)) * dt),
        "chattering_N": float(np.sum(np.abs(np.diff(u, axis=0)))),
        "peak_thrust_N": float(np.max(np.abs(u))),
        "max_forward_thrust_N": float(np.max(u)),
        "max_reverse_thrust_N": float(np.min(u)),
        "time_saturated_s": float(np.nansum(ts["saturated"]) * dt),
    }
    if not np.all(np.isnan(ts["rho0"])):
        rho = np.column_stack([ts["rho0"], ts["rho1"], ts["rho2"]])
        out["rho_final"] = rho[-1].tolist()
        out["rho_peak"] = np.max(rho, axis=0).tolist()
        if rho_max is not None:
            out["rho_time_at_max_s"] = (np.sum(rho >= np.asarray(rho_max, dtype=float), axis=0) * dt).tolist()
    if "x_hat" in ts and not np.all(np.isnan(ts["x_hat"])):
        eh = np.sqrt((ts["x"] - ts["x_hat"]) ** 2 + (ts["y"] - ts["y_hat"]) ** 2 + (ts["z"] - ts["z_hat"]) ** 2)
        out["rms_estimate_position_m"] = rms(eh)
        out["rms_estimate_yaw_deg"] = math.degrees(rms(wrap_angle(ts["psi"] - ts["psi_hat"])))
        if "u_true" in ts and not np.all(np.isnan(ts["u_true"])):
            ev = np.sqrt(sum((ts[f"{c}_true"] - ts[f"{c}_hat"]) ** 2 for c in ("u", "v", "w")))
            out["rms_estimate_linear_velocity_m_s"] = rms(ev)
    return out
