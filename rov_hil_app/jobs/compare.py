"""``rov-hil compare``: ASMC, SMC and PID on the same scenario, seed and conditions, as a table.

The paper claims the adaptive controller needs less excessive control input than conventional robust
control; the table shows effort, chattering and peak thrust next to the accuracy so that claim can
be read off honestly for this vehicle and these conditions.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

from rov_hil.control.factory import CONTROLLERS
from rov_hil_app.jobs.simulate import SimOptions, figures, run_simulation, write_outputs
from rov_hil_app.progress import Progress

#: (metric, heading, format[, factor]) of each column of the table
COLUMNS: list[tuple] = [
    ("time_to_reach_s", "reach 5cm/1° [s]", "{:.2f}"),
    ("rms_position_after_reach_m", "RMS after reach [mm]", "{:.2f}", 1000.0),
    ("peak_position_error_after_10s_m", "peak err t≥10 s [mm]", "{:.1f}", 1000.0),
    ("peak_yaw_error_after_10s_deg", "peak yaw t≥10 s [°]", "{:.3f}"),
    ("control_effort_N_s", "effort ∫Σ|u| [N·s]", "{:.0f}"),
    ("chattering_N", "chattering TV(u) [N]", "{:.0f}"),
    ("peak_thrust_N", "peak thrust [N]", "{:.1f}"),
    ("time_saturated_s", "saturated [s]", "{:.2f}"),
]


def run_comparison(base: SimOptions, out_dir: str | Path | None = None, controllers=CONTROLLERS,
                   progress: Progress | None = None, plots: bool = True, flight_log: bool = True) -> list[dict]:
    """Run each controller with otherwise identical options; returns one summary per controller.

    With ``out_dir`` each run's outputs go to ``out_dir/<controller>/`` (with ``flight_log``, its
    flight log ``flight.mcap`` too) and, with ``plots``, the overlay of every controller's error and
    thrust to ``out_dir/compare.png``. ``progress`` (total: every controller's duration) follows the
    runs one after the other.
    """
    rows, series = [], {}
    for i, name in enumerate(controllers):
        if progress is not None:
            progress.note = name
        log_path = Path(out_dir) / name / "flight.mcap" if out_dir is not None and flight_log else None
        res = run_simulation(replace(base, controller=name), flight_log=log_path, progress=progress,
                             progress_offset_s=i * base.resolved_duration())
        if out_dir is not None:
            write_outputs(res, Path(out_dir) / name, plots=False)
            series[name] = res.timeseries.frame()
        rows.append(res.summary)
    if out_dir is not None and plots and rows:
        figures({}, "write_comparison_figure", series, out_dir, f"{base.scenario} · seed {base.seed}",
                rows[0]["acceptance"])
    return rows


def format_table(rows: list[dict], scenario: str, seed: int, reference: str = "shaped") -> str:
    """A fixed-width text table, one row per controller."""
    head = ["controller"] + [c[1] for c in COLUMNS]
    widths = [max(10, len(h)) for h in head]
    lines = [f"scenario {scenario}{'' if reference == 'shaped' else f' ({reference} reference)'}, seed {seed} (same truth model, disturbance and noise for every controller)",
             "  ".join(h.rjust(w) for h, w in zip(head, widths))]
    for r in rows:
        m = r["metrics"]
        cells = [r["controller"]]
        for c in COLUMNS:
            v = m[c[0]] * (c[3] if len(c) > 3 else 1.0)
            cells.append("—" if (isinstance(v, float) and math.isnan(v)) else c[2].format(v))
        lines.append("  ".join(x.rjust(w) for x, w in zip(cells, widths)))
    return "\n".join(lines)
