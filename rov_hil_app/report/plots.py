"""Paper-style figures of a run (Hoang & Kreuzer figs. 3-6) plus tracking error, thrust and ρ̂, as PNG;
a comparison's overlay of its controllers; a sweep's distributions.

matplotlib is the ``plots`` extra (``pip install 'rov_hil[plots]'``), imported only inside the
functions here, on its non-interactive Agg backend; called by the CLI only, never by library code.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from rov_hil_app.report.metrics import position_error, yaw_error

#: what to tell a user whose install has no matplotlib
INSTALL_HINT = "figures need matplotlib: pip install 'rov_hil[plots]'"
#: ρ̂_i's unit: eq. 9 bounds the generalized disturbance force ‖δ‖ [N] by ρ0 + ρ1‖e‖ + ρ2‖ė‖
RHO_UNITS = ("N", "N/m", "N·s/m")


class PlotsUnavailable(ImportError):
    """matplotlib is not installed (the ``plots`` extra); the message says how to get it."""


def available() -> bool:
    """Whether matplotlib can be imported (without importing it)."""
    import importlib.util  # noqa: PLC0415

    try:
        return importlib.util.find_spec("matplotlib") is not None
    except (ImportError, ValueError):
        return False


def _plt():
    try:
        import matplotlib  # noqa: PLC0415
    except ImportError:
        raise PlotsUnavailable(INSTALL_HINT) from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    return plt


def _positive(x: np.ndarray) -> np.ndarray:
    """``x`` for a log axis: an exact zero (the start on the reference) has no logarithm: a gap."""
    x = np.asarray(x, dtype=float)
    return np.where(x > 0, x, np.nan)


def _bounds(acceptance: dict | None, t_end: float) -> tuple[list, list]:
    """Position [mm] and yaw [°] bounds of the scenario's acceptance checks: (value, t0, t1, label)."""
    pos, yaw = [], []
    for name, c in (acceptance or {}).items():
        if name == "position_within_5cm_after_10s":
            pos.append((1000.0 * c["bound_m"], 10.0, t_end, f"peak bound {100 * c['bound_m']:g} cm, t ≥ 10 s"))
        elif name == "yaw_within_1deg_after_10s":
            yaw.append((c["bound_deg"], 10.0, t_end, f"peak bound {c['bound_deg']:g}°, t ≥ 10 s"))
        elif name == "rms_position_after_15s":
            pos.append((1000.0 * c["bound_m"], 15.0, t_end, f"RMS bound {1000 * c['bound_m']:g} mm, t ≥ 15 s"))
        elif name == "rms_position_last_10s":
            pos.append((1000.0 * c["bound_m"], max(0.0, t_end - 10.0), t_end,
                        f"RMS bound {1000 * c['bound_m']:g} mm, last 10 s"))
    return pos, yaw


def _error_axes(ax_pos, ax_yaw, t, ts, label=None, **style) -> None:
    ax_pos.plot(t, _positive(1000.0 * position_error(ts)), label=label, **style)
    ax_yaw.plot(t, _positive(np.degrees(yaw_error(ts))), label=label, **style)


def _finish_error_axes(ax_pos, ax_yaw, bounds) -> None:
    pos, yaw = bounds
    for ax, marks in ((ax_pos, pos), (ax_yaw, yaw)):
        for i, (v, t0, t1, lab) in enumerate(marks):
            ax.hlines(v, t0, t1, colors="k", linestyles=("--", ":")[i % 2], lw=1.0, label=lab)
        ax.set_yscale("log")  # errors span decades: metres at the start, millimetres once settled
        ax.grid(True, which="both", alpha=0.4)
    ax_pos.set_ylabel("‖p − p_d‖ [mm]")
    ax_yaw.set_ylabel("|ψ − ψ_d| [°]")
    ax_yaw.set_xlabel("t [s]")


def write_figures(ts: dict, out_dir: str | Path, title: str, acceptance: dict | None = None) -> list[str]:
    """Write fig3 (x, y, z), fig4 (φ, θ, ψ), fig5 (x, y vs desired), fig6 (x-y plane), the tracking
    error vs time with the ``acceptance`` checks' bounds (``summary.json``'s), thrust and ρ̂.

    Raises
    ------
    PlotsUnavailable
        matplotlib is not installed.
    """
    plt = _plt()
    out = Path(out_dir)
    t = ts["t"]
    files = []

    def save(fig, name):
        fig.suptitle(title)
        fig.tight_layout()
        p = out / name
        fig.savefig(p, dpi=110)
        plt.close(fig)
        files.append(p.name)

    fig, axs = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    for ax, c, lab in zip(axs, ["x", "y", "z"], ["x [m]", "y [m]", "z [m] (down)"]):
        ax.plot(t, ts[c], label="actual")
        ax.plot(t, ts[f"{c}_d"], "--", label="desired")
        ax.set_ylabel(lab)
        ax.grid(True)
    axs[0].legend()
    axs[-1].set_xlabel("t [s]")
    save(fig, "fig3_position.png")

    fig, axs = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    for ax, c, lab in zip(axs, ["phi", "theta", "psi"], ["φ [rad]", "θ [rad]", "ψ [rad]"]):
        ax.plot(t, ts[c], label="actual")
        ax.plot(t, ts[f"{c}_d"], "--", label="desired")
        ax.set_ylabel(lab)
        ax.grid(True)
    axs[0].legend()
    axs[-1].set_xlabel("t [s]")
    save(fig, "fig4_attitude.png")

    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(t, ts["x"], label="x")
    ax.plot(t, ts["x_d"], "--", label="x desired")
    ax.plot(t, ts["y"], label="y")
    ax.plot(t, ts["y_d"], "--", label="y desired")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("[m]")
    ax.grid(True)
    ax.legend()
    save(fig, "fig5_xy_time.png")

    fig, ax = plt.subplots(figsize=(6, 6))
    ax.plot(ts["y"], ts["x"], label="actual")
    ax.plot(ts["y_d"], ts["x_d"], "--", label="desired")
    ax.set_xlabel("y (east) [m]")
    ax.set_ylabel("x (north) [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True)
    ax.legend()
    save(fig, "fig6_plane.png")

    fig, (ax_pos, ax_yaw) = plt.subplots(2, 1, figsize=(7, 5.5), sharex=True)
    _error_axes(ax_pos, ax_yaw, t, ts, label="error")
    _finish_error_axes(ax_pos, ax_yaw, _bounds(acceptance, float(t[-1]) if t.size else 0.0))
    for ax in (ax_pos, ax_yaw):
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    save(fig, "error.png")

    u = np.column_stack([ts[f"u{i + 1}"] for i in range(8)])
    fig, ax = plt.subplots(figsize=(7, 4))
    for i in range(u.shape[1]):
        ax.plot(t, u[:, i], lw=0.8, label=f"u{i + 1}")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("thrust [N]")
    ax.grid(True)
    ax.legend(ncol=4, fontsize=7)
    save(fig, "thrust.png")

    if not np.all(np.isnan(ts["rho0"])):  # one axes each: ρ̂0 is tens of newtons, ρ̂1 and ρ̂2 tenths
        fig, axs = plt.subplots(3, 1, figsize=(7, 6), sharex=True)
        terms = ("", " · ‖e‖", " · ‖ė‖")
        for i, ax in enumerate(axs):
            ax.plot(t, ts[f"rho{i}"], color=f"C{i}")
            ax.set_ylabel(f"ρ̂{i} [{RHO_UNITS[i]}]")
            ax.set_title(f"bound term ρ̂{i}{terms[i]} of ‖δ‖ [N] (eq. 9)", fontsize=8, loc="left")
            ax.grid(True)
        axs[-1].set_xlabel("t [s]")
        save(fig, "rho.png")
    return files


def write_comparison_figure(runs: dict, out_dir: str | Path, title: str, acceptance: dict | None = None) -> str:
    """The controllers of a comparison on common axes: position and yaw error vs time (log), and
    the total thrust Σ|u| [N] with its integral, the control effort, in the legend.

    ``runs`` maps a controller to its time series (the same scenario and seed for each).

    Raises
    ------
    PlotsUnavailable
        matplotlib is not installed.
    """
    plt = _plt()
    fig, (ax_pos, ax_yaw, ax_u) = plt.subplots(3, 1, figsize=(8, 8.5), sharex=True)
    t_end = 0.0
    for i, (name, ts) in enumerate(runs.items()):
        t = ts["t"]
        t_end = max(t_end, float(t[-1]) if t.size else 0.0)
        _error_axes(ax_pos, ax_yaw, t, ts, label=name, color=f"C{i}", lw=0.9)
        u = np.abs(np.column_stack([ts[c] for c in sorted((c for c in ts if c[:1] == "u" and c[1:].isdigit()),
                                                          key=lambda c: int(c[1:]))]))
        total = np.nansum(u, axis=1)
        effort = float(np.sum(total) * (t[1] - t[0])) if t.size > 1 else math.nan  # as the table's effort
        ax_u.plot(t, total, color=f"C{i}", lw=0.7, label=f"{name}: ∫Σ|u| dt = {effort:.0f} N·s")
    _finish_error_axes(ax_pos, ax_yaw, _bounds(acceptance, t_end))
    ax_pos.legend(fontsize=7)
    ax_u.set_ylabel("Σ|u| [N]")
    ax_u.set_xlabel("t [s]")
    ax_u.grid(True)
    ax_u.legend(fontsize=7)
    ax_yaw.set_xlabel("")
    fig.suptitle(title)
    fig.tight_layout()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    fig.savefig(out / "compare.png", dpi=110)
    plt.close(fig)
    return "compare.png"


#: how the sweep figure labels and scales a runs.csv column: (axis label, factor)
_SWEEP_AXES = {
    "peak_error_m": ("peak position error t ≥ 10 s [mm]", 1000.0),
    "rms_error_m": ("RMS position error [mm]", 1000.0),
    "peak_yaw_error_deg": ("peak yaw error t ≥ 10 s [°]", 1.0),
    "control_effort_N_s": ("control effort ∫Σ|u| [N·s]", 1.0),
    "chattering_N": ("chattering TV(u) [N]", 1.0),
    "time_saturated_s": ("time saturated [s]", 1.0),
    "rho0_max": ("largest ρ̂0 [N]", 1.0),
}


def write_sweep_figures(rows: list[dict], traces: dict, out_dir: str | Path, controllers, columns, worst: int,
                        title: str) -> list[str]:
    """A sweep's figures: the distribution of each column per controller (box and every run as a
    dot), and the position error vs time of each controller's ``worst`` runs (largest peak error after
    10 s, or largest error of a run too short for that)."""
    plt = _plt()
    out = Path(out_dir)
    ok = [r for r in rows if not r.get("error")]
    cols = [c for c in columns if c in _SWEEP_AXES]
    ncol = 2
    nrow = (len(cols) + ncol - 1) // ncol
    fig, axs = plt.subplots(nrow, ncol, figsize=(9, 2.6 * nrow))
    axs = np.atleast_1d(axs).ravel()
    rng = np.random.default_rng(0)  # the dots' horizontal jitter only
    for ax, c in zip(axs, cols):
        label, k = _SWEEP_AXES[c]
        data = [np.array([r[c] * k for r in ok if r["controller"] == name and np.isfinite(r.get(c, np.nan))])
                for name in controllers]
        ax.boxplot([d if d.size else [np.nan] for d in data], showfliers=False)
        ax.set_xticks(range(1, len(controllers) + 1), controllers)
        for i, d in enumerate(data):
            ax.plot(i + 1 + rng.uniform(-0.12, 0.12, d.size), d, ".", ms=4, alpha=0.7)
        ax.set_ylabel(label, fontsize=8)
        ax.grid(True, axis="y")
    for ax in axs[len(cols):]:
        ax.set_visible(False)
    fig.suptitle(f"{title}: distributions per controller")
    fig.tight_layout()
    fig.savefig(out / "sweep_distributions.png", dpi=110)
    plt.close(fig)

    fig, axs = plt.subplots(len(controllers), 1, figsize=(8, 2.8 * len(controllers)), sharex=True, squeeze=False)
    for ax, name in zip(axs[:, 0], controllers):
        def badness(r, name=name):
            """The peak error after 10 s; a run too short for it: its largest error."""
            tr = traces.get((name, r["seed"]))
            return r["peak_error_m"] if np.isfinite(r["peak_error_m"]) else max(tr["error_m"]) if tr else -np.inf

        mine = sorted((r for r in ok if r["controller"] == name), key=badness, reverse=True)[:worst]
        for r in mine:
            tr = traces.get((name, r["seed"]))
            if tr is not None:
                ax.plot(tr["t"], 1000.0 * np.asarray(tr["error_m"]), lw=0.9, label=f"seed {r['seed']}")
        ax.axhline(50.0, color="k", ls="--", lw=0.8)
        ax.axvline(10.0, color="k", ls=":", lw=0.8)
        ax.set_yscale("log")
        ax.set_ylabel(f"{name}: ‖p − p_d‖ [mm]", fontsize=8)
        ax.grid(True, which="both", alpha=0.4)
        if mine:
            ax.legend(fontsize=7)
    axs[-1, 0].set_xlabel("t [s]  (dashed: the 5 cm bound, which holds from t = 10 s)")
    fig.suptitle(f"{title}: worst runs by peak error")
    fig.tight_layout()
    fig.savefig(out / "sweep_worst_runs.png", dpi=110)
    plt.close(fig)
    return ["sweep_distributions.png", "sweep_worst_runs.png"]
