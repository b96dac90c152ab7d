"""``rov-hil faults``: the fault campaign.

Each kind of :data:`firmware_sim.faults.KINDS` (or those asked for) is injected in turn into the loop
test — ``rov-hil sil`` in lockstep: the control node and the simulated vehicle, two processes over
Zenoh — while the vehicle keeps station under the paper's conditions. One run without a fault is the
reference. Each run gives one row: fault → detected after → reaction → outcome (largest deviation
from the station after the onset, thrust spikes, armed at the end, data lost), and a verdict against
the bounds of :class:`CampaignSettings`. The table goes to ``DIR/faults.md`` and ``DIR/faults.csv``;
``docs/faults.md`` holds the measured one and the reaction each kind is meant to get.

Lockstep makes every row reproducible: ``rov-hil sil --scenario station-keeping --fault SPEC`` with
the row's fault and seed gives the same numbers. The mode machine's failsafes (GCS and pilot-input
loss, the leak) fly with the scripted operator (``--operator-script``) and are judged on their own
reaction (:data:`OUTCOMES`). Two kinds run on wall clocks (``--realtime``) instead, so their rows
differ from run to run by the host's timing: the node kill (the kill comes at a wall-clock onset)
and a load on the vehicle computer (``cpu_overload``: in lockstep it would only slow the wall
clock; its reaction column counts the deadlines the loop missed). Whenever a row runs on wall
clocks, a run without a fault on them (``none (real time)``) is in the table as well: the misses
and stalls the host causes by itself, to read those rows against. Rows on wall clocks are assessed
in the fault's window and one second after it (a node kill's lasts to the end).
"""

from __future__ import annotations

import csv
import json
import logging
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from firmware_sim.faults import KINDS, Fault
from rov_hil.errors import ConfigError
from rov_hil_app.progress import Progress

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CampaignSettings:
    """How each fault is run and judged."""

    duration_s: float = 20.0  # [s] of station keeping per run
    onset_s: float = 8.0  # [s] the fault starts (the vehicle has settled on the station by then)
    fault_duration_s: float = 4.0  # [s] of a sensor, transport or CAN bus fault and a load; thruster and
    #                                ESC faults last to the end
    seed: int = 0
    thruster: int = 1  # the thruster a thruster fault hits (a horizontal one)
    spike_n: float = 10.0  # [N] a rise of a thruster's commanded thrust within one tick above this is a spike
    deviation_m: float = 0.25  # [m] largest distance from the station after the onset, while the core controls
    recovered_m: float = 0.05  # [m] largest distance from the station in the last second of the run
    operator_fault_duration_s: float = 7.0  # [s] of a GCS or pilot-input loss: past FS_GCS_TIMEOUT (5 s), so
    #                                          the failsafe fires and clears within the run
    killed_node: str = "driver"  # the node a node_kill row kills (in a real-time run on the simulated CAN bus)

    def fault(self, kind: str) -> Fault:
        """The campaign's fault of ``kind``."""
        k = KINDS[kind]
        if k.acts_on in ("thrusters", "can") and k.targets:  # a thruster or its ESC: to the end
            return Fault(kind, self.onset_s, target=self.thruster)
        if k.acts_on == "operator":
            return Fault(kind, self.onset_s, self.operator_fault_duration_s)
        if k.acts_on == "node":
            return Fault(kind, self.onset_s, target=k.target_names.index(self.killed_node))
        return Fault(kind, self.onset_s, math.inf if k.single_sample else self.fault_duration_s)

    def run_options(self, fault: Fault | None, realtime: bool = False) -> dict:
        """The ``SilOptions`` of the fault's run beyond the scenario: a fault of the CAN bus or its
        devices and a driver kill on the simulated CAN bus; a node kill (timed on the wall clock) and
        a load on the vehicle computer (in lockstep it only slows the wall clock) in real time, as
        the reference with ``realtime``; a failsafe of the mode machine (operator kinds, the leak)
        with the scripted operator."""
        acts_on = "" if fault is None else fault.spec.acts_on
        killed = fault.spec.target_names[fault.index] if fault is not None and acts_on == "node" else ""
        return {"bus": "can" if acts_on == "can" or killed == "driver" else None,
                "realtime": realtime or acts_on in ("node", "computer"),
                "operator_script": acts_on in ("operator", "vehicle")}


#: The kinds the campaign runs by default: every kind. The rows of the mode machine's failsafes (the
#: operator kinds, the leak) fly with the scripted operator (``rov-hil sil --operator-script``: the
#: vehicle armed in POSHOLD from 0.1 s); the node kill and cpu_overload run in real time; the CAN bus
#: faults on the simulated CAN bus.
CAMPAIGN_KINDS = tuple(sorted(KINDS))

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
    """One row of the table from a finished run's outputs (its folder and ``summary.json``).

    A kind of :data:`OUTCOMES` is judged on its reaction (:func:`judge_outcome`). The rows of a
    real-time run (a node kill, a load, the reference on wall clocks) are the wall clock's, so they
    are not reproducible to the tick as the lockstep rows are, and the host stalls such a loop now
    and then by itself: they are assessed from the onset to one second after the fault's end (a
    node kill's: to the end of the run).
    """
    from rov_hil.runtime.recorder import read_log  # noqa: PLC0415
    from rov_hil.runtime.timeseries import read_csv  # noqa: PLC0415
    from rov_hil_app.report.metrics import position_error, yaw_error  # noqa: PLC0415

    ts = read_csv(out_dir / "timeseries.csv")
    t = ts["t"]
    onset = fault.onset_s if fault is not None else settings.onset_s
    after = t >= onset
    # on wall clocks the host stalls the loop now and then by itself (the reference on wall clocks
    # shows it): a real-time row's spikes and misses are counted in its window and one second after
    # it (a node kill lasts: its window runs to the end)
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
    th = np.array([r["_tick_time"] for r in health], dtype=float) * 1e-9
    flagged = np.array([r["estimate_health"] != 0 or r["sensor_flags"] != 0 or r["failsafe"] != 0 for r in health])
    seen = th[(th >= onset) & (th < until) & flagged]
    masks = [(tm, mask) for tm, mask in summary.get("thruster_health", []) if tm >= onset]
    c, rc = summary["counters"], (reference or {}).get("counters", {})
    isolated = [(tm, k, gain) for tm, k, gain in c.get("isolations", []) if tm >= onset]
    times = [float(seen[0])] if seen.size else []
    times += [float(masks[0][0])] if masks else []
    loop = log.topic("/control/loop")
    missed = _missed_deadlines(loop, onset, end)  # on wall clocks only
    later = _missed_deadlines(loop, end, math.inf) if wall else None
    times += [missed["first_s"]] if missed else []
    times += [float(isolated[0][0])] if isolated else []
    est = summary.get("estimator", {})
    ref_est = (reference or {}).get("estimator", {})
    rejected = sum(v.get("rejected", 0) for v in est.values()) - sum(v.get("rejected", 0) for v in ref_est.values())
    reactions = []
    stale = 0
    for r in health:
        if onset <= r["_tick_time"] * 1e-9 < until:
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
    if wall:  # in the window, from the row's own ticks (the counters hold the host's stalls elsewhere)
        degraded = int(np.sum(window & (ts["health"] == 1)))
        bad = int(np.sum(window & (ts["health"] == 2) & (ts["armed"] == 1)))
    if degraded > 0:
        reactions.append(f"estimate coasting {degraded / summary['rate_hz']:.2f} s")
    if bad > 0:
        reactions.append(f"estimate bad: neutral {bad / summary['rate_hz']:.2f} s")
    whole = " in the whole run" if wall else ""  # counted per run, not per tick: not in the window alone
    slewed = c.get("slew_limited_ticks", 0) - rc.get("slew_limited_ticks", 0)
    if slewed > 0:
        reactions.append(f"thrust slew-limited on {slewed} ticks{whole}")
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
    row = {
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
    if fault is not None and fault.kind in OUTCOMES:
        row = judge_outcome(fault, OUTCOMES[fault.kind], row, ts, log, summary, settings, rise,
                            holds=within and final <= settings.recovered_m, out_dir=out_dir)
    return row


@dataclass(frozen=True)
class Outcome:
    """The safe reaction a kind's row is judged against, where it is not "keep the station, armed"
    (docs/faults.md): a failsafe of the mode machine that must fire in its window and leave the
    vehicle in its mode, or a node kill that must end in neutral thrust."""

    failsafe: str = ""  # a key of rov_hil.supervisor.types.FAILSAFE_BIT that must rise ("" = none)
    holds_station: bool = True  # the station bounds still apply (a hold mode), else not (SURFACE, drift)
    clears: bool = False  # the failsafe clears once the fault ends
    neutral: bool = False  # node kill: neutral commands from the kill on, the simulated ESCs stopped


#: Kinds whose safe reaction is a failsafe or neutral thrust; the others must keep the station.
OUTCOMES = {
    "gcs_loss": Outcome("gcs", clears=True),
    "pilot_input_loss": Outcome("pilot_input", clears=True),
    "leak": Outcome("leak", holds_station=False),
    "node_kill": Outcome(holds_station=False, neutral=True),
}
NEUTRAL_TICKS = 3  # [ticks] after a driver kill the commands are neutral from this many control ticks on


def failsafe_window(kind: str, operator: str = "default", vehicle: str = "bluerov2_heavy"):
    """(earliest, latest) [s] after the onset the kind's failsafe may fire, and the mode it leaves.

    GCS and pilot-input loss: the failsafe's timeout counts from the last heartbeat / stick input
    before the onset, at most one period of the scripted operator earlier, and fires on the first
    tick past it (+ one tick). The leak: the detector's next reading, within one of its periods.
    The mode: the action's (``ACTION_MODE``), or the scripted operator's POSHOLD for a warning or
    neutral sticks.
    """
    from firmware_sim.operator_script import OperatorScriptSettings  # noqa: PLC0415
    from rov_hil.config import load_vehicle  # noqa: PLC0415
    from rov_hil.estimation.specs import SensorSpecs  # noqa: PLC0415
    from rov_hil.supervisor import Mode, load_operator_config  # noqa: PLC0415
    from rov_hil.supervisor.config import FailsafeRule, LeakRule  # noqa: PLC0415
    from rov_hil.supervisor.types import ACTION_MODE  # noqa: PLC0415

    fs = load_operator_config(operator).failsafe
    script = OperatorScriptSettings()
    v = load_vehicle(vehicle)
    dt = 1.0 / v.control_rate_hz
    rule: FailsafeRule | LeakRule
    if kind == "gcs_loss":
        rule, lo, hi = fs.gcs, fs.gcs.timeout_s - script.heartbeat_period_s, fs.gcs.timeout_s + dt
    elif kind == "pilot_input_loss":
        rule, lo, hi = fs.pilot_input, fs.pilot_input.timeout_s - script.input_period_s, fs.pilot_input.timeout_s + dt
    else:
        rule, lo, hi = fs.leak, 0.0, 1.0 / SensorSpecs.from_config(v).leak.rate_hz + dt
    return lo, hi, ACTION_MODE.get(rule.action, Mode(script.mode))


def judge_outcome(fault: Fault, expect: Outcome, row: dict, ts: dict, log, summary: dict,
                  settings: CampaignSettings, rise: np.ndarray, *, holds: bool, out_dir: Path) -> dict:
    """The row of a kind with an :data:`OUTCOMES` entry: detection, reaction and verdict from the
    flight log (``/control/health`` failsafe bits and events, ``/control/status`` mode and
    ``/actuator/thrusters/cmd``), the spikes and data loss as for every row."""
    from rov_hil.supervisor.types import FAILSAFE_BIT  # noqa: PLC0415

    onset = fault.onset_s
    ok = row["spikes"] == 0 and row["data_lost"] == 0 and (holds or not expect.holds_station)
    reactions = []
    if expect.failsafe:
        lo, hi, mode = failsafe_window(fault.kind)
        health, status = log.topic("/control/health"), log.topic("/control/status")
        th = np.array([r["_tick_time"] for r in status], dtype=float) * 1e-9
        bits = np.array([int(r["failsafe"]) for r in status])
        modes = np.array([int(r["mode"]) for r in status])
        armed = np.array([int(r["armed"]) for r in status])
        on = (bits & FAILSAFE_BIT[expect.failsafe]) != 0
        hit = np.flatnonzero(on & (th >= onset))
        for r in health:
            if r["_tick_time"] * 1e-9 >= onset:
                reactions += [f"{e} at +{r['_tick_time'] * 1e-9 - onset:.3f} s" for e in r["events"]
                              if e.startswith(("failsafe", "mode"))]
        if hit.size:
            k = int(hit[0])
            after = th >= th[k]
            active = after & on
            row["detected_after_s"] = round(float(th[k] - onset), 3)
            i = int(np.searchsorted(ts["t"], th[k] - 1e-9))
            step = float(rise[i]) if i < len(rise) else math.nan
            reactions.append(f"{mode.name} from +{th[k] - onset:.3f} s, force step at the entry {step:.2f} N")
            ok = ok and lo < th[k] - onset <= hi + 1e-9 and bool(np.all(modes[active] == int(mode)))
            ok = ok and bool(armed[-1] == 1)
            if expect.clears:
                ok = ok and not on[-1] and math.isfinite(fault.end_s)
            if fault.kind == "leak":  # SURFACE ascends (or holds at the surface): never deeper than at the entry
                z = ts["z"][ts["t"] >= th[k]]
                ok = ok and bool(np.nanmax(z) - z[0] <= settings.recovered_m)
                reactions.append(f"z {z[0]:.3f} → {z[-1]:.3f} m")
        else:
            reactions.append(f"failsafe {expect.failsafe} never fired")
            ok = False
    if expect.neutral:
        ok = ok and _judged_neutral(fault, summary, log, out_dir, reactions, row)
    row["reaction"] = "; ".join(reactions) or row["reaction"]
    row["passed"] = bool(ok)
    return row


def _judged_neutral(fault: Fault, summary: dict, log, out_dir: Path, reactions: list, row: dict) -> bool:
    """A killed node: commands neutral from :data:`NEUTRAL_TICKS` control ticks after the kill to the
    end, and the simulated ESCs off once their newest command is older than their timeout (+ 2 ticks).

    Timed on the wall clock (a real-time run): the kill's time and the ticks around it differ from
    run to run, so the row is not reproducible to the tick.
    """
    from rov_hil.runtime.timeseries import read_csv  # noqa: PLC0415

    name = fault.spec.target_names[fault.index]
    t_kill = summary.get("node_kills", {}).get(name)
    if t_kill is None:
        reactions.append(f"{name} was not killed")
        return False
    t = log.column("/actuator/thrusters/cmd", "t_sample")
    armed = log.column("/actuator/thrusters/cmd", "armed")
    normalized = log.column("/actuator/thrusters/cmd", "normalized")
    after = np.flatnonzero(t > t_kill)
    off = (armed == 0) & ~np.any(normalized != 0, axis=1)
    first = after[off[after]][0] if off[after].any() else None
    neutral = after.size > NEUTRAL_TICKS and bool(off[after[NEUTRAL_TICKS:]].all())
    tr = read_csv(out_dir / "firmware_sim_trace.csv")
    dt = 1.0 / summary["rate_hz"]
    timeout = summary["simulator"]["esc_timeout_s"]
    t_last = float(np.nanmax(tr["t"] - tr["cmd_age"]))  # when the ESCs took their newest command
    gap = tr["t"] - t_last
    esc_on = tr["esc_on"] == 1.0
    escs_off = bool(not esc_on[gap > timeout + 2 * dt].any())
    stopped = [t1 for _, t1 in summary["simulator"]["esc_stops"] if t1 >= t_kill]
    if first is not None:
        row["detected_after_s"] = round(float(t[first] - t_kill), 3)
        reactions.append(f"{name} killed at {t_kill:.3f} s (wall clock); neutral commands from "
                         f"+{t[first] - t_kill:.3f} s ({'to the end' if neutral else 'NOT to the end'})")
    else:
        reactions.append(f"{name} killed at {t_kill:.3f} s; never neutral")
    reactions.append(f"ESCs stopped at +{stopped[0] - t_kill:.3f} s (timeout {timeout:g} s)" if stopped
                     else "ESCs never stopped")
    return neutral and escs_off and bool(stopped)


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


def run_campaign(kinds, settings: CampaignSettings, out_dir: str | Path,
                 progress: Progress | None = None) -> list[dict]:
    """Run the reference and one run per kind; returns the rows (reference first).

    Each finished row is logged (INFO) and moves ``progress`` (default: the status line on stderr) on.

    A kind on wall clocks (``cpu_overload``, ``node_kill``) adds a reference on wall clocks
    (``none (real time)``), judged as a row against the lockstep reference like the faults' rows.
    """
    from rov_hil_app.jobs.sil import SilOptions, run_sil, write_summary  # noqa: PLC0415

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows, reference = [], None
    faults = [settings.fault(k) for k in kinds]
    # a row on wall clocks gets a reference on wall clocks beside the lockstep one: what the host
    # alone does to the loop (its deadline misses, its stalls) is then in the table too
    todo: list[tuple[Fault | None, dict]] = [(f, settings.run_options(f)) for f in faults]
    on_wall = any(options["realtime"] for _, options in todo)
    todo = [(None, settings.run_options(None))] + ([(None, settings.run_options(None, realtime=True))]
                                                   if on_wall else []) + todo
    if progress is None:
        progress = Progress("faults", settings.duration_s * len(todo))
    for i, (fault, options) in enumerate(todo):
        name = ("reference_realtime" if options["realtime"] else "reference") if fault is None else fault.kind
        opts = SilOptions(scenario="station-keeping", duration=settings.duration_s, seed=settings.seed,
                          faults=() if fault is None else (fault,), **options)
        run_dir = out / name
        summary = run_sil(opts, run_dir)
        write_summary(summary, run_dir, plots=False)
        control = json.loads((run_dir / "control_summary.json").read_text())["report"]
        summary = {**summary, "estimator": control.get("estimator", {})}
        row = assess(fault, run_dir, summary, settings, reference)
        if fault is None and options["realtime"]:
            row["fault"] = "none (real time)"
        elif fault is None:
            reference = summary
        rows.append(row)
        log.info("[%d/%d] %s: %s (peak %.1f cm, %s)", i + 1, len(todo), row["fault"],
                 "pass" if row["passed"] else "FAIL", 100 * row["peak_deviation_m"], row["reaction"])
        progress.update((i + 1) * settings.duration_s, note=f"{i + 1}/{len(todo)} runs", force=True)
    progress.close()
    write_table(rows, out, settings)
    return rows


#: unit and meaning of each faults.csv column (``faults.schema.json``)
SCHEMA = {
    "fault": ("", "the fault (KIND[:TARGET]@ONSET[+DURATION][*MAG]); none: the reference"),
    "detected_after_s": ("s", "from the onset to the first reaction seen (empty: none)"),
    "reaction": ("", "what the stack did (events, failsafes, health)"),
    "peak_deviation_m": ("m", "largest distance from the station after the onset"),
    "final_error_m": ("m", "distance from the station at the end"),
    "peak_yaw_error_deg": ("deg", "largest yaw error after the onset"),
    "largest_rise_n": ("N", "largest rise of a thruster's commanded |thrust| from one tick to the next"),
    "spikes": ("1", "ticks with a rise above the spike bound"), "armed_at_end": ("", "armed at the end (True/False)"),
    "data_lost": ("1", "flight-log records dropped or missing"), "passed": ("", "the verdict (True/False)"),
}


def write_table(rows: list[dict], out: Path, settings: CampaignSettings) -> None:
    """``faults.csv`` (its units in ``faults.schema.json``), ``faults.md`` and ``campaign.json`` in ``out``."""
    from rov_hil.runtime.timeseries import write_schema  # noqa: PLC0415

    with open(out / "faults.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS)
        w.writeheader()
        w.writerows(rows)
    write_schema(out / "faults.csv", [{"column": c, "unit": SCHEMA[c][0], "description": SCHEMA[c][1]}
                                      for c in COLUMNS], "one row per fault of the campaign, the reference first")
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
    p.add_argument("--seed", type=number(0, 2**32 - 1, integer=True), default=0,
                   help="random seed of every run, 0..2^32-1 (default 0)")
    p.add_argument("--out", required=True, help="output folder")
    p.set_defaults(func=cmd_faults)
