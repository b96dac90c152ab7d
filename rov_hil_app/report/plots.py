"""Paper-style figures of a run (Hoang & Kreuzer figs. 3-6) plus thrust and ρ̂, written as PNG.

Uses matplotlib's non-interactive Agg backend; called by the CLI only, never by library code.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def write_figures(ts: dict, out_dir: str | Path, title: str) -> list[str]:
    """Write fig3 (x, y, z), fig4 (φ, θ, ψ), fig5 (x, y vs desired), fig6 (x-y plane), thrust, ρ̂."""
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

    u = np.column_stack([ts[f"u{i + 1}"] for i in range(8)])
    fig, ax = plt.subplots(figsize=(7, 4))
    for i in range(u.shape[1]):
        ax.plot(t, u[:, i], lw=0.8, label=f"u{i + 1}")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("thrust [N]")
    ax.grid(True)
    ax.legend(ncol=4, fontsize=7)
    save(fig, "thrust.png")

    if not np.all(np.isnan(ts["rho0"])):
        fig, ax = plt.subplots(figsize=(7, 3.5))
        for i in range(3):
            ax.plot(t, ts[f"rho{i}"], label=f"ρ̂{i}")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("adaptive bound estimates")
        ax.grid(True)
        ax.legend()
        save(fig, "rho.png")
    return files


#: how the sweep figure labels and scales a runs.csv column: (axis label, factor)
_SWEEP_AXES = {
    "peak_error_m": ("peak position error t ≥ 10 s [mm]", 1000.0),
    "rms_error_m": ("RMS position error [mm]", 1000.0),
    "peak_yaw_error_deg": ("peak yaw error t ≥ 10 s [°]", 1.0),
    "control_effort_N_s": ("control effort ∫Σ|u| [N·s]", 1.0),
    "chattering_N": ("chattering TV(u) [N]", 1.0),
    "time_saturated_s": ("time saturated [s]", 1.0),
    "rho0_max": ("largest ρ̂0", 1.0),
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
