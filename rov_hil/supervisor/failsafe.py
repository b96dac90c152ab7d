"""Which failsafes hold this tick: a pure evaluation of the tick's inputs against the configured rules.

Each failsafe has a condition with a start time; a timed one (estimator, thruster) fires once its
condition has lasted ``timeout_s``; the others carry their timeout in the condition itself (GCS
heartbeat and pilot input older than it, an overrun streak of ``streak_ticks``). The leak fires on
the first wet reading and its condition is latched from then on (``ModeState.leak_t``): water in the
hull does not go away because a probe dries. A failsafe whose action is ``none`` never fires. The mode machine acts on the rising edge
(:func:`rov_hil.supervisor.machine.step`).
"""

from __future__ import annotations

from rov_hil.estimation.health import usable
from rov_hil.supervisor.config import FailsafeSettings, ModeSettings
from rov_hil.supervisor.types import FAILSAFE_BIT, FAILSAFE_ORDER, Action, ModeState, TickInputs

#: failsafes whose condition must last ``timeout_s`` before they fire (their onset is kept)
TIMED = ("estimator", "thruster")


def conditions(settings: ModeSettings, fs: FailsafeSettings, state: ModeState, w, tick: TickInputs,
               health: int) -> dict[str, float | None]:
    """[s] since when each failsafe's condition holds (None: it does not hold).

    ``w`` is the tick's working state (armed, mode, the GCS and pilot times and the leak latch as of
    this tick).
    """
    t = float(tick.t)
    full_mask = (1 << fs.thruster_count) - 1
    gcs_ref = None
    if w.gcs_seen:
        gcs_ref = w.gcs_last_t if w.armed_t is None else max(w.gcs_last_t, w.armed_t)
    pilot_ref = None
    if w.armed and w.mode in settings.manual_modes:
        pilot_ref = w.armed_t if w.last_input_t is None else max(w.last_input_t, w.armed_t)
    return {
        "gcs": gcs_ref if gcs_ref is not None and t - gcs_ref > fs.gcs.timeout_s else None,
        "pilot_input": pilot_ref if pilot_ref is not None and t - pilot_ref > fs.pilot_input.timeout_s else None,
        "estimator": (state.onset[2] if state.onset[2] is not None else t) if not usable(health) else None,
        "thruster": ((state.onset[3] if state.onset[3] is not None else t)
                     if (int(tick.thruster_healthy_mask) & full_mask) != full_mask else None),
        "overrun": t if int(tick.overrun_streak) >= fs.overrun.streak_ticks else None,
        "leak": w.leak_t,
    }


def evaluate_failsafes(settings: ModeSettings, fs: FailsafeSettings, state: ModeState, w, tick: TickInputs,
                       health: int) -> tuple[int, list[str], list, list[str]]:
    """The failsafe bits of this tick.

    Returns
    -------
    bits : int
        :class:`~rov_hil.supervisor.types.Failsafe` bits active now.
    rising : list of str
        Failsafes that fire this tick (active now, not on the previous tick), in priority order.
    onset : list
        The new condition start times per failsafe (kept for the timed ones, None otherwise).
    cleared : list of str
        Failsafes active on the previous tick whose condition no longer holds.
    """
    t = float(tick.t)
    held = conditions(settings, fs, state, w, tick, health)
    bits = 0
    rising: list[str] = []
    cleared: list[str] = []
    onset = []
    for name in FAILSAFE_ORDER:
        rule = getattr(fs, name)
        start = held[name]
        onset.append(start if name in TIMED else None)
        if start is None or rule.action == Action.NONE:
            if state.failsafe_bits & FAILSAFE_BIT[name]:
                cleared.append(name)
            continue
        if name in TIMED and t - start < rule.timeout_s:
            continue
        bits |= FAILSAFE_BIT[name]
        if not state.failsafe_bits & FAILSAFE_BIT[name]:
            rising.append(name)
    return bits, rising, onset, cleared
