"""Per-tick time series of a run, kept in a preallocated array and written as CSV.

Columns (header row first): ``t``; the true state ``x … psi`` [m, rad] (empty without truth); the
reference ``x_d … psi_d``; ``u1 … u8`` the thrust each thruster actually produced [N]; ``rho0 …
rho2`` (empty for non-adaptive controllers); then the estimate, commanded thrust, body wrench,
‖s‖ and the allocator's saturation flag. Units and meanings: :func:`schema`, written beside the
CSV as ``timeseries.schema.json``.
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


def schema(n_thrusters: int = 8) -> list[dict]:
    """Unit and meaning of every column of :func:`columns`, in order (the sidecar
    ``timeseries.schema.json`` that :meth:`TimeseriesRecorder.write_csv` writes next to the CSV)."""
    lin, rot = ("m", "rad"), ("m/s", "rad/s")
    pose = [(c, lin[i // 3]) for i, c in enumerate(POSE)]
    vel = [(c, rot[i // 3]) for i, c in enumerate(VEL)]
    out = [("t", "s", "simulated time")]
    out += [(c, u, f"true {c} (earth frame NED, z down; Euler angles)") for c, u in pose]
    out += [(f"{c}_d", u, f"reference {c}") for c, u in pose]
    out += [(f"u{i + 1}", "N", f"thrust thruster {i + 1} produced") for i in range(n_thrusters)]
    out += [("rho0", "N", "ASMC bound estimate ρ̂0 (eq. 9: ‖δ‖ ≤ ρ0 + ρ1‖e‖ + ρ2‖ė‖); empty: not adaptive"),
            ("rho1", "N/m", "ASMC bound estimate ρ̂1, per metre of ‖e‖"),
            ("rho2", "N·s/m", "ASMC bound estimate ρ̂2, per metre per second of ‖ė‖")]
    out += [(f"{c}_hat", u, f"estimated {c}") for c, u in pose]
    out += [(f"{c}_hat", u, f"estimated body velocity {c}") for c, u in vel]
    out += [(f"{c}_true", u, f"true body velocity {c}") for c, u in vel]
    out += [(f"u_cmd{i + 1}", "N", f"thrust commanded to thruster {i + 1}") for i in range(n_thrusters)]
    out += [(f"tau_{c}", "N" if i < 3 else "N·m", f"controller's body wrench {c}") for i, c in enumerate("XYZKMN")]
    out += [("s_norm", "m/s, rad/s", "‖s‖ of the sliding variable s = ė + Λe (translational and rotational parts)"),
            ("saturated", "1", "1 when the allocator saturated a thruster"),
            ("armed", "1", "1 when the command was armed"),
            ("health", "1", "estimate health: 0 ok, 1 degraded (coasting), 2 bad")]
    return [{"column": c, "unit": u, "description": d} for c, u, d in out]


def write_schema(csv_path: str | Path, entries: list[dict], about: str) -> Path:
    """Write ``<name>.schema.json`` next to ``csv_path``: what the file is and, per column, its unit
    and meaning (``entries``: ``{"column", "unit", "description"}``). Returns the sidecar's path."""
    import json  # noqa: PLC0415

    p = Path(csv_path)
    side = p.with_name(p.stem + ".schema.json")
    side.write_text(json.dumps({"file": p.name, "description": about, "columns": entries}, indent=2,
                               ensure_ascii=False) + "\n")
    return side


class TimeseriesRecorder:
    """Collect one row per tick; NaN marks an empty cell (written as an empty field)."""

    def __init__(self, n_rows: int, n_thrusters: int = 8):
        self.cols = columns(n_thrusters)
        self.index = {c: i for i, c in enumerate(self.cols)}
        self.data = np.full((n_rows, len(self.cols)), np.nan)
        self.n = 0
        self._nt = n_thrusters
        ix = self.index
        # the column blocks a row fills, found once (the row is written every tick)
        self._eta, self._thrust, self._nu = (slice(ix[c], ix[c] + k) for c, k in
                                             (("x", 6), ("u1", n_thrusters), ("u_true", 6)))
        self._ref, self._rho, self._eta_hat, self._nu_hat, self._cmd, self._tau = (
            slice(ix[c], ix[c] + k) for c, k in
            (("x_d", 6), ("rho0", 3), ("x_hat", 6), ("u_hat", 6), ("u_cmd1", n_thrusters), ("tau_X", 6)))
        self._flags = (ix["s_norm"], ix["saturated"], ix["armed"], ix["health"])

    def add(self, t: float, inputs, out) -> None:
        row = self.data[self.n]
        row[0] = t
        tr = inputs.truth
        if tr is not None:
            row[self._eta] = tr.eta
            row[self._thrust] = tr.thrust
            row[self._nu] = tr.nu
        if out.reference is not None:
            row[self._ref] = out.reference.eta
        st = out.status
        if self._adaptive:
            row[self._rho] = st.rho
        row[self._eta_hat] = out.estimate.eta
        row[self._nu_hat] = out.estimate.nu
        row[self._cmd] = out.command.force
        row[self._tau] = st.tau
        i_s, i_sat, i_armed, i_health = self._flags
        row[i_s] = st.s_norm
        row[i_sat] = float(out.saturated)
        row[i_armed] = float(out.command.armed)
        row[i_health] = float(out.estimate.health)
        self.n += 1

    _adaptive = True

    def set_adaptive(self, adaptive: bool) -> None:
        self._adaptive = adaptive

    def column(self, name: str) -> np.ndarray:
        return self.data[: self.n, self.index[name]]

    def frame(self) -> dict[str, np.ndarray]:
        return {c: self.data[: self.n, i] for i, c in enumerate(self.cols)}

    def write_csv(self, path: str | Path) -> None:
        """The rows as CSV, and the columns' units beside it (:func:`schema`).

        Header, then one line per row: each value as ``repr`` of its float, NaN as an empty field. The
        rows are formatted in blocks of Python floats and handed to the CSV writer together (``tolist``
        once per block instead of a numpy scalar per value); the bytes are those of a row-by-row
        ``writerow``.
        """
        with open(path, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(self.cols)
            for start in range(0, self.n, self._CSV_BLOCK):
                block = self.data[start:min(start + self._CSV_BLOCK, self.n)].tolist()
                w.writerows(["" if v != v else repr(v) for v in row] for row in block)  # v != v: NaN
        write_schema(path, schema(self._nt), "one row per control tick of a run")

    _CSV_BLOCK = 1024  # rows formatted per batch


def read_csv(path: str | Path) -> dict[str, np.ndarray]:
    """Read a timeseries CSV back into columns (empty cells → NaN)."""
    with open(path, newline="") as f:
        r = csv.reader(f)
        header = next(r)
        rows = [[float(v) if v != "" else np.nan for v in row] for row in r]
    arr = np.array(rows, dtype=float).reshape(-1, len(header))
    return {c: arr[:, i] for i, c in enumerate(header)}
