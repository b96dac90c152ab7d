"""Per-tick time series of a run, kept in a preallocated array and written as CSV.

Columns (header row first): ``t``; the true state ``x … psi`` [m, rad] (empty without truth); the
reference ``x_d … psi_d``; ``u1 … u8`` the thrust each thruster actually produced [N]; ``rho0 …
rho2`` (empty for non-adaptive controllers); then the estimate, commanded thrust, body wrench,
‖s‖ and the allocator's saturation flag.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

POSE = ["x", "y", "z", "phi", "theta", "psi"]
VEL = ["u", "v", "w", "p", "q", "r"]


def columns(n_thrusters: int = 8) -> list[str]:
    return (
        ["t"]
        + POSE
        + [f"{c}_d" for c in POSE]
        + [f"u{i + 1}" for i in range(n_thrusters)]
        + ["rho0", "rho1", "rho2"]
        + [f"{c}_hat" for c in POSE]
        + [f"{c}_hat" for c in VEL]
        + [f"{c}_true" for c in VEL]
        + [f"u_cmd{i + 1}" for i in range(n_thrusters)]
        + ["tau_X", "tau_Y", "tau_Z", "tau_K", "tau_M", "tau_N", "s_norm", "saturated", "armed", "health"]
    )


class TimeseriesRecorder:
    """Collect one row per tick; NaN marks an empty cell (written as an empty field)."""

    def __init__(self, n_rows: int, n_thrusters: int = 8):
        self.cols = columns(n_thrusters)
        self.index = {c: i for i, c in enumerate(self.cols)}
        self.data = np.full((n_rows, len(self.cols)), np.nan)
        self.n = 0
        self._nt = n_thrusters

    def add(self, t: float, inputs, out) -> None:
        row = self.data[self.n]
        ix = self.index
        nt = self._nt
        row[0] = t
        tr = inputs.truth
        if tr is not None:
            row[ix["x"]:ix["x"] + 6] = tr.eta
            row[ix["u1"]:ix["u1"] + nt] = tr.thrust
            row[ix["u_true"]:ix["u_true"] + 6] = tr.nu
        if out.reference is not None:
            row[ix["x_d"]:ix["x_d"] + 6] = out.reference.eta
        st = out.status
        if self._adaptive:
            row[ix["rho0"]:ix["rho0"] + 3] = st.rho
        row[ix["x_hat"]:ix["x_hat"] + 6] = out.estimate.eta
        row[ix["u_hat"]:ix["u_hat"] + 6] = out.estimate.nu
        row[ix["u_cmd1"]:ix["u_cmd1"] + nt] = out.command.force
        row[ix["tau_X"]:ix["tau_X"] + 6] = st.tau
        row[ix["s_norm"]] = st.s_norm
        row[ix["saturated"]] = float(out.saturated)
        row[ix["armed"]] = float(out.command.armed)
        row[ix["health"]] = float(out.estimate.health)
        self.n += 1

    _adaptive = True

    def set_adaptive(self, adaptive: bool) -> None:
        self._adaptive = adaptive

    def column(self, name: str) -> np.ndarray:
        return self.data[: self.n, self.index[name]]

    def frame(self) -> dict[str, np.ndarray]:
        return {c: self.data[: self.n, i] for i, c in enumerate(self.cols)}

    def write_csv(self, path: str | Path) -> None:
        """Header, then one line per row: each value as ``repr`` of its float, NaN as an empty field.

        The rows are formatted in blocks of Python floats and handed to the CSV writer together
        (``tolist`` once per block instead of a numpy scalar per value); the bytes are those of a
        row-by-row ``writerow``.
        """
        with open(path, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(self.cols)
            for start in range(0, self.n, self._CSV_BLOCK):
                block = self.data[start:min(start + self._CSV_BLOCK, self.n)].tolist()
                w.writerows(["" if v != v else repr(v) for v in row] for row in block)  # v != v: NaN

    _CSV_BLOCK = 1024  # rows formatted per batch


def read_csv(path: str | Path) -> dict[str, np.ndarray]:
    """Read a timeseries CSV back into columns (empty cells → NaN)."""
    with open(path, newline="") as f:
        r = csv.reader(f)
        header = next(r)
        rows = [[float(v) if v != "" else np.nan for v in row] for row in r]
    arr = np.array(rows, dtype=float).reshape(-1, len(header))
    return {c: arr[:, i] for i, c in enumerate(header)}
