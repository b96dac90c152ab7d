"""``rov-hil faults``: the fault campaign.

Each kind of :data:`firmware_sim.faults.KINDS` (or those asked for) is injected in turn into the loop
test — ``rov-hil sil`` in lockstep: the control node and the simulated vehicle, two processes over
Zenoh — while the vehicle keeps station under the paper's conditions. One run without a fault is the
reference. Each run gives one row: fault → detected after → reaction → outcome (largest deviation
from the station after the onset, thrust spikes, armed at the end, data lost), and a verdict against
the bounds of :class:`CampaignSettings`. The table goes to ``DIR/faults.md`` and ``DIR/faults.csv``;
``docs/faults.md`` holds the measured one and the reaction each kind is meant to get.

Lockstep makes every row reproducible: ``rov-hil sil --scenario station-keeping --fault SPEC`` with
the row's fault and seed gives the same numbers. A load on the vehicle computer (``cpu_overload``)
only slows the wall clock in lockstep: its row runs on wall clocks (``--realtime``), its numbers
vary from run to run, and its reaction column counts the deadlines the loop missed. A run without a
fault on wall clocks (``none (real time)``) is then in the table as well: the misses and stalls the
host causes by itself, to read the load's row against.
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
        if k.acts_on in ("thrusters", "can") and k.targets:  # a thruster or its ESC: to the end
            return Fault(kind, self.onset_s, target=self.thruster)
        return Fault(kind, self.onset_s, math.inf if k.single_sample else self.fault_duration_s)


#: The kinds the campaign runs by default. The lockstep loop test keeps station on the scenario
#: without the operator's mode machine, so the failsafes of the mode machine (the leak's among them)
#: are outside it: the leak failsafe is tested in the closed loop with a ground station's inputs
#: (``tests/integration/test_leak_failsafe.py``).
CAMPAIGN_KINDS = tuple(sorted(k for k, v in KINDS.items() if v.acts_on != "vehicle"))

#: Kinds the stack does not handle (docs/faults.md): their rows fail, and that is what they show.
#: can_frame_loss at its default 20 %: most IMU samples are lost, and the estimate's corrections
#: after coasting make the thrust jump (spikes; 10 % passes).
UNHANDLED = ("thruster_reversed", "can_frame_loss")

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
    # on wall clocks the host stalls the loop now and then by itself (the reference on wall clocks
    # shows it): a load's spikes and misses are counted in its window and one second after it
    end = (fault.end_s if fault is not None else onset + settings.fault_duration_s) + 1.0
    wall = summary.get("mode") == "realtime"
    window = after & (t < end) if wall else after
    until = end if wall else math.inf
    err = position_error(ts)
    u = np.column_stack([ts[f"u_cmd{i + 1}"] for i in range(8)])
    rise = _rise(u)
    # detection: the first tick from the onset on at which the control node saw something wrong
    log = read_log(out_dir / "flight.mcap")
    health = log.topic("/control/health")
    th = np.array([r["_log_time"] for r in health], dtype=float) * 1e-9
    flagged = np.array([r["estimate_health"] != 0 or r["sensor_flags"] != 0 or r["failsafe"] != 0 for r in health])
    seen = th[(th >= onset) & (th < until) & flagged]
    masks = [(tm, mask) for tm, mask in summary.get("thruster_health", []) if tm >= onset]
    times = [float(seen[0])] if seen.size else []
    times += [float(masks[0][0])] if masks else []
    loop = log.topic("/control/loop")
    missed = _missed_deadlines(loop, onset, end)  # on wall clocks only
    later = _missed_deadlines(loop, end, math.inf) if wall else None
    times += [missed["first_s"]] if missed else []
    est = summary.get("estimator", {})
    ref_est = (reference or {}).get("estimator", {})
    rejected = sum(v.get("rejected", 0) for v in est.values()) - sum(v.get("rejected", 0) for v in ref_est.values())
    reactions = []
    stale = 0
    for r in health:
        if onset <= r["_log_time"] * 1e-9 < until:
            stale |= int(r["sensor_flags"])
    if stale:
        reactions.append("stale: " + ", ".join(n for i, n in enumerate(("arm", "imu", "depth")) if stale >> i & 1))
    c, rc = summary["counters"], (reference or {}).get("counters", {})
    if masks:
        reactions.append(f"thruster status {masks[0][1]:08b}, reallocated ×{c['reallocations'] - rc.get('reallocations', 0)}")
    degraded = c["degraded_ticks"] - rc.get("degraded_ticks", 0)
    bad = c["unhealthy_ticks"] - rc.get("unhealthy_ticks", 0)
    if wall:  # in the window, from the row's own ticks (the counters hold the host's stalls elsewhere)
        degraded = int(np.sum(window & (ts["health"] == 1)))
        bad = int(np.sum(window & (ts["health"] == 2) & (ts["armed"] == 1)))
    if degraded > 0:
        reactions.append(f"estimate coasting {degraded / summary['rate_hz']:.2f} s")
    if bad > 0:
        reactions.append(f"estimate bad: neutral {bad / summary['rate_hz']:.2f} s")
    whole = " in the whole run" if wall else ""  # counted per run, not per tick: not in the window alone
    if rejected > 0:
        reactions.append(f"gate rejected {rejected} samples{whole}")
        if not times and not wall:
            times.append(onset)  # a rejected sample is seen at once; its tick is not logged
    if missed:
        reactions.append(f"deadline misses {missed['overruns']} ({missed['skipped']} skipped, longest stall "
                         f"{1e3 * missed['longest_s']:.0f} ms)")
    elif wall:
        reactions.append("no deadline missed")
    if later:
        reactions.append(f"after the window {later['overruns']} more (longest stall {1e3 * later['longest_s']:.0f} ms)")
    lost = summary.get("dropped_inputs", {})
    if lost and lost != (reference or {}).get("dropped_inputs", {}):
        reactions.append("inputs dropped" + whole + " " + ", ".join(f"{ch}:{r}" for ch, rs in lost.items() for r in rs))
    fl = summary["flight_log_ticks"]
    data_lost = int(fl.get("dropped", 0)) + int(summary["ticks"] - fl.get("written", 0)) + int(not log.complete)
    spikes = int(np.sum(rise[window] > settings.spike_n))
    peak = float(err[window].max()) if window.any() else math.nan
    final = float(err[t >= t[-1] - 1.0].max())
    armed_end = bool(ts["armed"][-1] == 1)
    # held neutral on a bad estimate, the vehicle drifts with the sea by design: then the bound is
    # on getting back to the station, not on the drift
    within = peak <= settings.deviation_m or bad > 0
    passed = spikes == 0 and data_lost == 0 and within and final <= settings.recovered_m and armed_end
    return {
        "fault": "none" if fault is None else fault.label(),
        "detected_after_s": round(min(times) - onset, 3) if times else None,
        "reaction": "—" if fault is None and not wall else "; ".join(reactions) or "none seen",
        "peak_deviation_m": round(peak, 4),
        "final_error_m": round(final, 4),
        "peak_yaw_error_deg": round(float(np.degrees(yaw_error(ts)[window].max())), 3),
        "largest_rise_n": round(float(rise[window].max()), 3),
        "spikes": spikes,
        "armed_at_end": armed_end,
        "data_lost": data_lost,
        "passed": bool(passed),
    }


def _missed_deadlines(loop: list, onset: float, end: float) -> dict | None:
    """Deadlines the loop missed from ``onset`` to ``end``, from its ``/control/loop`` records (None: none).

    Each record has the loop's running count of late ticks (``overruns``) and the deadline index it
    ran (``index``): a jump of the index by more than one is a run of deadlines skipped; the longest
    stall is the longest gap between two ticks that ran. In lockstep nothing is ever late.
    """
    rows = [r for r in loop if onset <= r["t"] < end]
    before = [r for r in loop if r["t"] < onset]
    if len(rows) < 2:
        return None
    base = before[-1] if before else rows[0]
    overruns = int(rows[-1]["overruns"]) - int(base["overruns"])
    if overruns <= 0:
        return None
    idx = np.array([base["index"]] + [r["index"] for r in rows])
    t = np.array([base["t"]] + [r["t"] for r in rows], dtype=float)
    late = [r for prev, r in zip([base] + rows, rows) if r["overruns"] > prev["overruns"]]
    return {"overruns": overruns, "skipped": int(np.sum(np.maximum(np.diff(idx) - 1, 0))),
            "longest_s": float(np.max(np.diff(t))), "first_s": float(late[0]["t"])}


def run_campaign(kinds, settings: CampaignSettings, out_dir: str | Path, progress=print) -> list[dict]:
    """Run the reference and one run per kind; returns the rows (reference first).

    A kind on wall clocks (``cpu_overload``) adds a reference on wall clocks (``none (real time)``),
    judged as a row against the lockstep reference like the faults' rows.
    """
    from rov_hil_app.jobs.sil import SilOptions, run_sil, write_summary  # noqa: PLC0415

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows, reference = [], None
    faults = [settings.fault(k) for k in kinds]
    # a row on wall clocks gets a reference on wall clocks beside the lockstep one: what the host
    # alone does to the loop (its deadline misses, its stalls) is then in the table too
    on_wall = any(f.spec.acts_on == "computer" for f in faults)
    todo = [(None, False)] + ([(None, True)] if on_wall else []) + [(f, f.spec.acts_on == "computer") for f in faults]
    t0 = time.monotonic()
    for i, (fault, realtime) in enumerate(todo):
        name = ("reference_realtime" if realtime else "reference") if fault is None else fault.kind
        on_can = fault is not None and fault.spec.acts_on == "can"  # a device's fault: the devices on their bus
        opts = SilOptions(scenario="station-keeping", duration=settings.duration_s, seed=settings.seed,
                          faults=() if fault is None else (fault,), bus="can" if on_can else None, realtime=realtime)
        run_dir = out / name
        summary = run_sil(opts, run_dir)
        write_summary(summary, run_dir, plots=False)
        control = json.loads((run_dir / "control_summary.json").read_text())["report"]
        summary = {**summary, "estimator": control.get("estimator", {})}
        row = assess(fault, run_dir, summary, settings, reference)
        if fault is None and realtime:
            row["fault"] = "none (real time)"
        elif fault is None:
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
