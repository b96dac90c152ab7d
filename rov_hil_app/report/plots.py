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
