"""``rov-hil faults``: the fault campaign.

Each kind of :data:`firmware_sim.faults.KINDS` (or those asked for) is injected in turn into the loop
test — ``rov-hil sil`` in lockstep: the control node and the simulated vehicle, two processes over
Zenoh — while the vehicle keeps station under the paper's conditions. One run without a fault is the
reference. Each run gives one row: fault → detected after → reaction → outcome (largest deviation
from the station after the onset, thrust spikes, armed at the end, data lost), and a verdict against
the bounds of :class:`CampaignSettings`. The table goes to ``DIR/faults.md`` and ``DIR/faults.csv``;
``docs/faults.md`` holds the measured one and the reaction each kind is meant to get.

Lockstep makes every row reproducible: ``rov-hil sil --scenario station-keeping --fault SPEC`` with
the row's fault and seed gives the same numbers.
"""

from __future__ import annotations

import csv
import json
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from firmware_sim.faults import KINDS, Fault
from rov_hil.errors import ConfigError


@dataclass(frozen=True)
class CampaignSettings:
    """How each fault is run and judged."""

    duration_s: float = 20.0  # [s] of station keeping per run
    onset_s: float = 8.0  # [s] the fault starts (the vehicle has settled on the station by then)
    fault_duration_s: float = 4.0  # [s] of a sensor or transport fault; thruster faults last to the end
    seed: int = 0
    thruster: int = 1  # the thruster a thruster fault hits (a horizontal one)
    spike_n: float = 10.0  # [N] a rise of a thruster's commanded thrust within one tick above this is a spike
    deviation_m: float = 0.25  # [m] largest distance from the station after the onset, while the core controls
    recovered_m: float = 0.05  # [m] largest distance from the station in the last second of the run

    def fault(self, kind: str) -> Fault:
        """The campaign's fault of ``kind``."""
        k = KINDS[kind]
        if k.acts_on in ("thrusters", "can"):
            return Fault(kind, self.onset_s, target=self.thruster)
        return Fault(kind, self.onset_s, math.inf if k.single_sample else self.fault_duration_s)


#: The kinds the campaign runs by default. The lockstep loop test keeps station on the scenario
#: without the operator's mode machine, so the failsafes of the mode machine (the leak's among them)
#: are outside it: the leak failsafe is tested in the closed loop with a ground station's inputs
#: (``tests/integration/test_leak_failsafe.py``).
CAMPAIGN_KINDS = tuple(sorted(k for k, v in KINDS.items() if v.acts_on != "vehicle"))

#: Kinds the stack does not handle (docs/faults.md): their rows fail, and that is what they show.
UNHANDLED: tuple[str, ...] = ()

COLUMNS = ("fault", "detected_after_s", "reaction", "peak_deviation_m", "final_error_m", "peak_yaw_error_deg",
           "largest_rise_n", "spikes", "armed_at_end", "data_lost", "passed")


def _rise(u: np.ndarray) -> np.ndarray:
    """Per tick: the largest rise of any thruster's commanded |thrust| from the tick before [N]."""
    a = np.abs(u)
    out = np.zeros(len(a))
    out[1:] = np.max(a[1:] - a[:-1], axis=1)
    return out


def assess(fault: Fault | None, out_dir: Path, summary: dict, settings: CampaignSettings,
           reference: dict | None = None) -> dict:
    """One row of the table from a finished run's outputs (its folder and ``summary.json``)."""
    from rov_hil.runtime.recorder import read_log  # noqa: PLC0415
    from rov_hil.runtime.timeseries import read_csv  # noqa: PLC0415
    from rov_hil_app.report.metrics import position_error, yaw_error  # noqa: PLC0415

    ts = read_csv(out_dir / "timeseries.csv")
    t = ts["t"]
    onset = fault.onset_s if fault is not None else settings.onset_s
    after = t >= onset
    err = position_error(ts)
    u = np.column_stack([ts[f"u_cmd{i + 1}"] for i in range(8)])
    rise = _rise(u)
    # detection: the first tick from the onset on at which the control node saw something wrong
    log = read_log(out_dir / "flight.mcap")
    health = log.topic("/control/health")
    th = np.array([r["_log_time"] for r in health], dtype=float) * 1e-9
    flagged = np.array([r["estimate_health"] != 0 or r["sensor_flags"] != 0 or r["failsafe"] != 0 for r in health])
    seen = th[(th >= onset) & flagged]
    masks = [(tm, mask) for tm, mask in summary.get("thruster_health", []) if tm >= onset]
    c, rc = summary["counters"], (reference or {}).get("counters", {})
    isolated = [(tm, k, gain) for tm, k, gain in c.get("isolations", []) if tm >= onset]
    times = [float(seen[0])] if seen.size else []
    times += [float(masks[0][0])] if masks else []
    times += [float(isolated[0][0])] if isolated else []
    est = summary.get("estimator", {})
    ref_est = (reference or {}).get("estimator", {})
    rejected = sum(v.get("rejected", 0) for v in est.values()) - sum(v.get("rejected", 0) for v in ref_est.values())
    reactions = []
    stale = 0
    for r in health:
        if r["_log_time"] * 1e-9 >= onset:
            stale |= int(r["sensor_flags"])
    if stale:
        reactions.append("stale: " + ", ".join(n for i, n in enumerate(("arm", "imu", "depth")) if stale >> i & 1))
    if masks:
        reactions.append(f"thruster status {masks[0][1]:08b}, reallocated ×{c['reallocations'] - rc.get('reallocations', 0)}")
    if isolated:
        reactions.append("isolated " + ", ".join(f"thruster {k} (gain error {gain:.2f})" for _, k, gain in isolated)
                         + f", reallocated ×{c['reallocations'] - rc.get('reallocations', 0)}")
    degraded = c["degraded_ticks"] - rc.get("degraded_ticks", 0)
    bad = c["unhealthy_ticks"] - rc.get("unhealthy_ticks", 0)
    if degraded > 0:
        reactions.append(f"estimate coasting {degraded / summary['rate_hz']:.2f} s")
    if bad > 0:
        reactions.append(f"estimate bad: neutral {bad / summary['rate_hz']:.2f} s")
    if rejected > 0:
        reactions.append(f"gate rejected {rejected} samples")
        if not times:
            times.append(onset)  # a rejected sample is seen at once; its tick is not logged
    lost = summary.get("dropped_inputs", {})
    if lost and lost != (reference or {}).get("dropped_inputs", {}):
        reactions.append("inputs dropped " + ", ".join(f"{ch}:{r}" for ch, rs in lost.items() for r in rs))
    fl = summary["flight_log_ticks"]
    data_lost = int(fl.get("dropped", 0)) + int(summary["ticks"] - fl.get("written", 0)) + int(not log.complete)
    spikes = int(np.sum(rise[after] > settings.spike_n))
    peak = float(err[after].max()) if after.any() else math.nan
    final = float(err[t >= t[-1] - 1.0].max())
    armed_end = bool(ts["armed"][-1] == 1)
    # held neutral on a bad estimate, the vehicle drifts with the sea by design: then the bound is
    # on getting back to the station, not on the drift
    within = peak <= settings.deviation_m or bad > 0
    passed = spikes == 0 and data_lost == 0 and within and final <= settings.recovered_m and armed_end
    return {
        "fault": "none" if fault is None else fault.label(),
        "detected_after_s": round(min(times) - onset, 3) if times else None,
        "reaction": "—" if fault is None else "; ".join(reactions) or "none seen",
        "peak_deviation_m": round(peak, 4),
        "final_error_m": round(final, 4),
        "peak_yaw_error_deg": round(float(np.degrees(yaw_error(ts)[after].max())), 3),
        "largest_rise_n": round(float(rise[after].max()), 3),
        "spikes": spikes,
        "armed_at_end": armed_end,
        "data_lost": data_lost,
        "passed": bool(passed),
    }


def run_campaign(kinds, settings: CampaignSettings, out_dir: str | Path, progress=print) -> list[dict]:
    """Run the reference and one run per kind; returns the rows (reference first)."""
    from rov_hil_app.jobs.sil import SilOptions, run_sil, write_summary  # noqa: PLC0415

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows, reference = [], None
    todo = [None] + [settings.fault(k) for k in kinds]
    t0 = time.monotonic()
    for i, fault in enumerate(todo):
        name = "reference" if fault is None else fault.kind
        on_can = fault is not None and fault.spec.acts_on == "can"  # a device's fault: the devices on their bus
        opts = SilOptions(scenario="station-keeping", duration=settings.duration_s, seed=settings.seed,
                          faults=() if fault is None else (fault,), bus="can" if on_can else None)
        run_dir = out / name
        summary = run_sil(opts, run_dir)
        write_summary(summary, run_dir, plots=False)
        control = json.loads((run_dir / "control_summary.json").read_text())["report"]
        summary = {**summary, "estimator": control.get("estimator", {})}
        row = assess(fault, run_dir, summary, settings, reference)
        if fault is None:
            reference = summary
        rows.append(row)
        elapsed = time.monotonic() - t0
        eta = elapsed / (i + 1) * (len(todo) - i - 1)
        progress(f"[{i + 1}/{len(todo)}] {row['fault']}: {'pass' if row['passed'] else 'FAIL'} "
                 f"(peak {100 * row['peak_deviation_m']:.1f} cm, {row['reaction']}); ETA {eta:.0f} s")
    write_table(rows, out, settings)
    return rows


def write_table(rows: list[dict], out: Path, settings: CampaignSettings) -> None:
    """``faults.csv``, ``faults.md`` and ``campaign.json`` in ``out``."""
    with open(out / "faults.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS)
        w.writeheader()
        w.writerows(rows)
    (out / "faults.md").write_text(format_table(rows) + "\n")
    (out / "campaign.json").write_text(json.dumps({"settings": asdict(settings), "rows": rows}, indent=2) + "\n")


def format_table(rows: list[dict]) -> str:
    """The rows as a Markdown table."""
    head = ("| fault | detected after [s] | reaction | peak deviation [cm] | final error [cm] | peak yaw error [°] "
            "| largest rise [N] | spikes | armed at end | data lost | verdict |")
    lines = [head, "|" + "---|" * 11]
    for r in rows:
        det = "—" if r["detected_after_s"] is None else f"{r['detected_after_s']:.3f}"
        lines.append(f"| `{r['fault']}` | {det} | {r['reaction']} | {100 * r['peak_deviation_m']:.1f} "
                     f"| {100 * r['final_error_m']:.1f} | {r['peak_yaw_error_deg']:.2f} | {r['largest_rise_n']:.2f} | {r['spikes']} "
                     f"| {'yes' if r['armed_at_end'] else 'no'} | {r['data_lost']} | {'pass' if r['passed'] else 'FAIL'} |")
    return "\n".join(lines)


def cmd_faults(a) -> int:
    kinds = list(CAMPAIGN_KINDS) if not a.kinds else [k.strip() for k in a.kinds.split(",") if k.strip()]
    unknown = [k for k in kinds if k not in KINDS]
    if unknown:
        raise ConfigError(f"unknown fault kind(s) {', '.join(unknown)}; known: {', '.join(sorted(KINDS))}")
    settings = CampaignSettings(duration_s=a.duration, onset_s=a.onset, seed=a.seed)
    if not settings.onset_s < settings.duration_s:
        raise ConfigError(f"--onset {a.onset} must be before the end of the run (--duration {a.duration})")
    rows = run_campaign(kinds, settings, a.out)
    print(format_table(rows))
    print(f"wrote {a.out}/ (faults.md, faults.csv, campaign.json, one folder per run)")
    return 0 if all(r["passed"] for r in rows) else 1


def add_parser(subparsers) -> None:
    """``rov-hil faults [--kinds K,...] [--duration S] [--onset S] [--seed N] --out DIR``."""
    from rov_hil_app.options import MAX_DURATION_S, number  # noqa: PLC0415

    p = subparsers.add_parser("faults", help="fault campaign: every fault kind in the loop test, as a table")
    p.add_argument("--kinds", default="",
                   help=f"comma-separated kinds (default the {len(CAMPAIGN_KINDS)} of the loop test: docs/faults.md)")
    p.add_argument("--duration", type=number(1.0, MAX_DURATION_S), default=CampaignSettings.duration_s,
                   help="[s] station keeping per run (default 20)")
    p.add_argument("--onset", type=number(0.0, MAX_DURATION_S), default=CampaignSettings.onset_s,
                   help="[s] when each fault starts (default 8)")
    p.add_argument("--seed", type=number(0, 2**32 - 1, integer=True), default=0)
    p.add_argument("--out", required=True, help="output folder")
    p.set_defaults(func=cmd_faults)
