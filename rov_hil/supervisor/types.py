"""The supervisor's vocabulary: modes, failsafes, actions, and what goes in and out of a tick.

Modes carry ArduSub's ``custom_mode`` numbers so a ground station shows them by name (the table is
in :mod:`rov_hil.supervisor`). Everything here is plain data.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntEnum, IntFlag
from typing import Sequence

import numpy as np

from rov_hil.contract.messages import LeakStatus, OperatorInput, OperatorRequest, Setpoint
from rov_hil.control.reference import ReferenceSample

OFF = "off"
OPEN_LOOP = "open_loop"
CLOSED_LOOP = "closed_loop"

#: η indices that are angles (wrapped differences)


class Mode(IntEnum):
    """Operator modes with ArduSub's ``custom_mode`` numbers."""

    STABILIZE = 0
    ALT_HOLD = 2
    AUTO = 3
    GUIDED = 4
    SURFACE = 9
    POSHOLD = 16
    MANUAL = 19


#: axes held by feedback per mode, η order (x, y, z, φ, θ, ψ)
HELD_AXES: dict[Mode, tuple[bool, ...]] = {
    Mode.MANUAL: (False,) * 6,
    Mode.STABILIZE: (False, False, False, True, True, True),
    Mode.ALT_HOLD: (False, False, True, True, True, True),
    Mode.POSHOLD: (True,) * 6,
    Mode.GUIDED: (True,) * 6,
    Mode.AUTO: (True,) * 6,
    Mode.SURFACE: (True,) * 6,
}

#: modes that use the estimate (refused, and left on an estimator failsafe, when it is bad)
NEEDS_ESTIMATE = frozenset(m for m, held in HELD_AXES.items() if any(held))


class Failsafe(IntFlag):
    """Bits of ``ModeDecision.failsafe_bits`` / ``ControlStatus.failsafe``."""

    GCS = 1 << 0
    PILOT_INPUT = 1 << 1
    ESTIMATOR = 1 << 2
    THRUSTER = 1 << 3
    OVERRUN = 1 << 4
    LEAK = 1 << 5


class Action(IntEnum):
    """Failsafe actions. Codes 0-4 are ArduSub's FS_GCS_ENABLE values; 5-7 extend them."""

    NONE = 0  # failsafe disabled: no bit, no event
    WARN = 1  # bit and event only
    DISARM = 2
    ALT_HOLD = 3  # enter depth hold
    SURFACE = 4  # enter surface mode
    POSHOLD = 5  # enter full station keeping
    NEUTRAL = 6  # sticks to neutral (no mode change)
    MANUAL = 7  # leave the closed-loop modes for MANUAL (estimator failsafe)


ACTION_MODE = {Action.ALT_HOLD: Mode.ALT_HOLD, Action.SURFACE: Mode.SURFACE, Action.POSHOLD: Mode.POSHOLD,
                Action.MANUAL: Mode.MANUAL}

#: actions that make sense per failsafe (a mode that needs the estimate cannot cure a bad estimate)
ALLOWED_ACTIONS: dict[str, frozenset[Action]] = {
    "gcs": frozenset(Action) - {Action.MANUAL},
    "pilot_input": frozenset({Action.NONE, Action.WARN, Action.NEUTRAL, Action.DISARM}),
    "estimator": frozenset({Action.NONE, Action.WARN, Action.DISARM, Action.MANUAL}),
    "thruster": frozenset(Action) - {Action.MANUAL, Action.NEUTRAL},
    "overrun": frozenset(Action) - {Action.MANUAL, Action.NEUTRAL},
    "leak": frozenset({Action.NONE, Action.WARN, Action.SURFACE}),  # ArduSub's FS_LEAK_ENABLE choices
}

#: ArduSub's FS_LEAK_ENABLE codes (0 disabled, 1 warn only, 2 enter surface mode) and the actions they mean
LEAK_ENABLE_CODES: dict[int, Action] = {0: Action.NONE, 1: Action.WARN, 2: Action.SURFACE}



# --- per-tick input and output --------------------------------------------------------------
@dataclass(frozen=True)
class TickInputs:
    """What the mode logic needs each tick (all times on the loop's time base).

    Attributes
    ----------
    t : float
        [s] tick time.
    eta : (6,) array
        [m, rad] estimated pose η̂ (``Estimate.eta``).
    estimate_health : int
        ``Estimate.health``: 0 ok, 1 degraded (coasting), 2 bad.
    eta_dot : (6,) array, optional
        [m/s, rad/s] estimated pose rate η̇ = J(η̂)ν̂ (earth frame). Makes mode entry match the
        vehicle's motion; without it the setpoint starts at rest.
    operator_inputs : sequence of OperatorInput
        Stick samples that arrived since the previous tick (the last one counts).
    requests : sequence of OperatorRequest
        Arm / disarm / mode requests that arrived since the previous tick, oldest first.
    setpoint : Setpoint, optional
        Newest external setpoint (used in GUIDED only).
    gcs_heartbeat_t : float, optional
        [s] time of the newest heartbeat from an allow-listed GCS (None: never seen).
    thruster_healthy_mask : int
        ``ThrusterStatus.healthy_mask``: bit i set = thruster i healthy.
    overrun_streak : int
        Consecutive ticks, up to the previous one, that missed their deadline.
    leak : sequence of LeakStatus
        The leak detector's readings that arrived since the previous tick (none: nothing new, or
        no detector; silence is not a leak).
    """

    t: float
    eta: np.ndarray
    estimate_health: int = 0
    eta_dot: np.ndarray | None = None
    operator_inputs: Sequence[OperatorInput] = ()
    requests: Sequence[OperatorRequest] = ()
    setpoint: Setpoint | None = None
    gcs_heartbeat_t: float | None = None
    thruster_healthy_mask: int = 0xFFFF
    overrun_streak: int = 0
    leak: Sequence[LeakStatus] = ()


@dataclass(frozen=True)
class ModeDecision:
    """What the control core must do this tick.

    Attributes
    ----------
    t : float
        [s] tick time.
    armed : bool
        False → the core publishes ``ThrusterCommand(armed=0)`` with neutral outputs.
    mode : Mode
        Active mode (``ControlStatus.mode``).
    control : {"off", "open_loop", "closed_loop"}
        off: zero thrust. open_loop: τ_v = ``wrench_body_open_loop`` (MANUAL). closed_loop: the
        controller tracks ``reference`` (or, for ``reference_source == "trajectory"``, the core's
        scenario trajectory) on the ``held`` axes, plus ``wrench_body_open_loop`` on the others.
    wrench_body_open_loop : (6,) array
        [N, N·m] body FRD wrench X, Y, Z, K, M, N from the sticks; zero on held axes and when off.
    held : (6,) bool array
        η axes (x, y, z, φ, θ, ψ) under feedback.
    reference : ReferenceSample or None
        η_d, η̇_d, η̈_d for the held axes (entries of free axes equal the estimate, rates zero);
        None when off, open loop or following the trajectory.
    reference_source : {"none", "hold", "setpoint", "trajectory"}
        Where the reference comes from: the shaped hold setpoint (STABILIZE, ALT_HOLD, POSHOLD,
        SURFACE), the shaped external setpoint (GUIDED), or the core's trajectory (AUTO).
    mode_t0 : float
        [s] time the active mode was entered (AUTO: the trajectory's t0).
    mode_entry_eta : (6,) array
        [m, rad] estimate at mode entry (AUTO: the trajectory's start pose).
    mode_changed : bool
        The mode changed or the vehicle armed this tick: re-initialise controller state bumplessly.
    blend : float
        [-] 0..1 cross-fade weight of the new output after ``mode_changed`` (reaches 1 after
        ``blend_time_s``); u = blend·u_new + (1 − blend)·u_at_change, as the control core
        applies it to the thrust.
    blend_start : bool
        The blend starts this tick (``blend`` is 0): a mode change, an arming, or a stick released
        with the setpoint captured at the estimate (the controller's error vanishes at once).
    failsafe_bits : int
        Active :class:`Failsafe` bits (``ControlStatus.failsafe``).
    events : tuple of str
        Human-readable events of this tick (mode changes, refusals, failsafes) for STATUSTEXT/logs.
    request_results : tuple of (source, seq, reason)
        The verdict on each request of this tick, in order: reason None = accepted, else why it
        was refused. Hand it to ``OperatorLink.acknowledge`` so the GCS gets a truthful COMMAND_ACK.
    """

    t: float
    armed: bool
    mode: Mode
    control: str
    wrench_body_open_loop: np.ndarray
    held: np.ndarray
    reference: ReferenceSample | None
    reference_source: str
    mode_t0: float
    mode_entry_eta: np.ndarray
    mode_changed: bool
    blend: float
    blend_start: bool
    failsafe_bits: int
    events: tuple[str, ...]
    request_results: tuple[tuple[int, int, str | None], ...] = ()


@dataclass(frozen=True)
class ModeState:
    """Everything the machine remembers between ticks (immutable; :func:`step` returns a new one)."""

    armed: bool = False
    mode: Mode = Mode.MANUAL
    mode_t0: float = 0.0
    mode_entry_eta: np.ndarray = field(default_factory=lambda: np.zeros(6))
    armed_t: float | None = None
    last_t: float | None = None
    last_input_t: float | None = None
    axes: np.ndarray = field(default_factory=lambda: np.zeros(4))  # shaped sticks x, y, z, r
    sp_p: np.ndarray = field(default_factory=lambda: np.zeros(6))
    sp_v: np.ndarray = field(default_factory=lambda: np.zeros(6))
    sp_a: np.ndarray = field(default_factory=lambda: np.zeros(6))  # the setpoint's acceleration (jerk-limited)
    sp_initialised: bool = False
    group_active: tuple[bool, bool, bool] = (False, False, False)  # horizontal, vertical, yaw sticks
    guided: Setpoint | None = None
    guided_t: float = 0.0
    gcs_seen: bool = False
    gcs_last_t: float | None = None
    onset: tuple = (None,) * 6  # condition start per failsafe (time), FAILSAFE_ORDER
    failsafe_bits: int = 0
    leak_t: float | None = None  # [s] tick that first took a wet leak reading: the leak is latched from then
    leak_mask: int = 0  # [-] every probe that has reported water (LeakStatus.wet_mask bits, latched)
    blend_t0: float = -math.inf
    surfaced: bool = False
    last_health: int = 0


FAILSAFE_ORDER = ("gcs", "pilot_input", "estimator", "thruster", "overrun", "leak")
FAILSAFE_BIT = {"gcs": int(Failsafe.GCS), "pilot_input": int(Failsafe.PILOT_INPUT), "estimator": int(Failsafe.ESTIMATOR),
        "thruster": int(Failsafe.THRUSTER), "overrun": int(Failsafe.OVERRUN), "leak": int(Failsafe.LEAK)}
