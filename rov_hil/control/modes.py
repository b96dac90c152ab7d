"""Operator modes, arming and failsafes: a pure state machine with time passed in.

Each control tick the core calls :func:`step` (or :meth:`ModeMachine.update`) with a
:class:`TickInputs` and gets back a :class:`ModeDecision`: armed or not, the active mode, whether the
tick is open loop (operator wrench, no feedback), closed loop (a pose reference on the held axes) or
off (disarmed: zero thrust), and the events of the tick. Nothing here does I/O or reads a clock.

Modes carry ArduSub's ``custom_mode`` numbers so a ground station shows them by name:

=========  ==  =============================================================================
MANUAL     19  sticks → body wrench scaled by ``max_force_N`` / ``max_moment_Nm``, no feedback
STABILIZE   0  roll/pitch levelled, heading held (yaw stick moves the heading setpoint),
               X, Y, Z open loop from the sticks
ALT_HOLD    2  STABILIZE plus depth held (z stick moves the depth setpoint)
POSHOLD    16  all six axes held; sticks move the setpoint smoothly (rate and accel limited)
GUIDED      4  external pose setpoint (MAVLink SET_POSITION_TARGET_LOCAL_NED or Zenoh), shaped
AUTO        3  scenario trajectory (the core's reference generator, started at mode entry)
SURFACE     9  controlled ascent to ``surface_z_m`` at ``surface_rate_m_s``, position held
=========  ==  =============================================================================

Setpoint shaping. Every held axis keeps a setpoint position ``p`` and velocity ``v``. An axis that is
not held tracks the estimate (``p = η``, ``v = η̇``), so a mode switch or arming starts the new
reference exactly where the vehicle is and moves as fast as it moves: no reference step, no thrust
step from the reference. A stick commands a setpoint *velocity*; ``v`` follows it with the
acceleration limit, ``p`` integrates ``v``, and while a stick is deflected ``p`` is kept within a
leash of the estimate. When a stick group returns to centre, ``p`` and ``v`` are captured from the
estimate (where the vehicle is, moving as it moves) and ``v`` brakes to zero at the ``brake_*``
deceleration: the vehicle stops where it was released plus the stopping distance v²/(2 a_brake)
(2.25 cm from 0.3 m/s at 2 m/s²) and never goes back to where it was before the move (ArduPilot
issue 28120).

Failsafes (bits in :class:`Failsafe`, published in ``ControlStatus.failsafe``), each with a timeout
and an :class:`Action`; defaults modelled on ArduSub (FS_GCS 5 s, FS_PILOT_INPUT 3 s):

- GCS: no heartbeat from an allow-listed GCS for ``timeout_s`` (armed only once a GCS was seen,
  as ArduSub does: a vehicle driven only by the local CLI has no GCS to lose);
- PILOT_INPUT: armed in a manual mode (MANUAL, STABILIZE, ALT_HOLD, POSHOLD) and no operator input
  for ``timeout_s``; the sticks are forced to neutral while it lasts whatever the action;
- ESTIMATOR: estimate bad (``Estimate.health == 2``) for ``timeout_s`` (a degraded estimate, coasting
  on its prediction, is still flown on);
- THRUSTER: a thruster unhealthy for ``timeout_s`` (the allocator already drops its column);
- OVERRUN: ``overrun_streak`` consecutive late ticks ≥ ``streak_ticks``.

An action runs once on the rising edge of its bit and only while armed; the bit stays set while the
condition lasts. A mode change forced by a failsafe to a mode that needs the estimate while the
estimate is bad becomes a disarm. Arming is refused while the estimate is not ok, while a
failsafe whose action is not ``none``/``warn`` is active, while the sticks are off centre, from a
source that is not allow-listed, and in a mode outside ``arming_modes``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import cached_property
from enum import IntEnum, IntFlag
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from rov_hil.config import Section, find_config, parse_toml
from rov_hil.contract.messages import OperatorInput, OperatorRequest, Setpoint
from rov_hil.control.reference import ReferenceSample
from rov_hil.errors import ConfigError
from rov_hil.estimation.health import HEALTH_BAD, HEALTH_OK, usable

OFF = "off"
OPEN_LOOP = "open_loop"
CLOSED_LOOP = "closed_loop"

#: η indices that are angles (wrapped differences)
_ANGLE = np.array([False, False, False, True, True, True])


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


_ACTION_MODE = {Action.ALT_HOLD: Mode.ALT_HOLD, Action.SURFACE: Mode.SURFACE, Action.POSHOLD: Mode.POSHOLD,
                Action.MANUAL: Mode.MANUAL}

#: actions that make sense per failsafe (a mode that needs the estimate cannot cure a bad estimate)
ALLOWED_ACTIONS: dict[str, frozenset[Action]] = {
    "gcs": frozenset(Action) - {Action.MANUAL},
    "pilot_input": frozenset({Action.NONE, Action.WARN, Action.NEUTRAL, Action.DISARM}),
    "estimator": frozenset({Action.NONE, Action.WARN, Action.DISARM, Action.MANUAL}),
    "thruster": frozenset(Action) - {Action.MANUAL, Action.NEUTRAL},
    "overrun": frozenset(Action) - {Action.MANUAL, Action.NEUTRAL},
}


# --- settings -------------------------------------------------------------------------------
@dataclass(frozen=True)
class FailsafeRule:
    """One failsafe: the condition must last ``timeout_s`` [s], then ``action`` runs."""

    timeout_s: float
    action: Action


@dataclass(frozen=True)
class OverrunRule:
    """Control-loop overrun failsafe: ``streak_ticks`` consecutive late ticks, then ``action``."""

    streak_ticks: int
    action: Action


@dataclass(frozen=True)
class FailsafeSettings:
    """All failsafes (``[failsafe.*]`` of ``config/operator/*.toml``)."""

    gcs: FailsafeRule = FailsafeRule(5.0, Action.POSHOLD)
    pilot_input: FailsafeRule = FailsafeRule(3.0, Action.NEUTRAL)
    estimator: FailsafeRule = FailsafeRule(0.5, Action.MANUAL)
    thruster: FailsafeRule = FailsafeRule(0.5, Action.WARN)
    overrun: OverrunRule = OverrunRule(100, Action.DISARM)
    thruster_count: int = 8

    def __post_init__(self):
        for name in ("gcs", "pilot_input", "estimator", "thruster", "overrun"):
            rule = getattr(self, name)
            if rule.action not in ALLOWED_ACTIONS[name]:
                allowed = ", ".join(sorted(a.name.lower() for a in ALLOWED_ACTIONS[name]))
                raise ConfigError(f"failsafe.{name}.action {rule.action.name.lower()!r} is not one of {allowed}")
            if name != "overrun" and not (math.isfinite(rule.timeout_s) and rule.timeout_s >= 0):
                raise ConfigError(f"failsafe.{name}.timeout_s must be a finite number ≥ 0, got {rule.timeout_s!r}")
        if self.overrun.streak_ticks < 1:
            raise ConfigError(f"failsafe.overrun.streak_ticks must be ≥ 1, got {self.overrun.streak_ticks!r}")
        if not 1 <= self.thruster_count <= 16:
            raise ConfigError(f"failsafe.thruster.count must be in 1..16, got {self.thruster_count!r}")


@dataclass(frozen=True)
class ModeSettings:
    """Mode behaviour (``[modes]`` of ``config/operator/*.toml``); SI units, per-axis where noted."""

    initial_mode: Mode = Mode.MANUAL
    max_force_n: np.ndarray = field(default_factory=lambda: np.array([60.0, 60.0, 80.0]))  # [N] X, Y, Z at full stick
    max_moment_nm: np.ndarray = field(default_factory=lambda: np.array([10.0, 10.0, 10.0]))  # [N·m] K, M, N
    pilot_gain: float = 1.0  # [-] scale on every stick
    stick_deadband: float = 0.05  # [-] |stick| below this is centre; the rest is rescaled to 0..1
    speed_xy_m_s: float = 0.3  # [m/s] setpoint speed at full stick, horizontal (POSHOLD, GUIDED)
    speed_z_m_s: float = 0.2  # [m/s] vertical (ALT_HOLD, POSHOLD, GUIDED)
    yaw_rate_rad_s: float = 0.5  # [rad/s] heading rate at full yaw stick
    accel_xy_m_s2: float = 0.5  # [m/s²] setpoint acceleration limit, horizontal
    accel_z_m_s2: float = 0.5  # [m/s²] vertical
    accel_yaw_rad_s2: float = 1.0  # [rad/s²] heading
    brake_xy_m_s2: float = 2.0  # [m/s²] setpoint deceleration with the stick centred, horizontal
    brake_z_m_s2: float = 2.0  # [m/s²] vertical
    brake_yaw_rad_s2: float = 4.0  # [rad/s²] heading
    level_rate_rad_s: float = 0.3  # [rad/s] roll/pitch setpoint rate toward level on mode entry
    level_accel_rad_s2: float = 1.0  # [rad/s²]
    leash_xy_m: float = 0.3  # [m] max setpoint lead over the estimate while a stick moves it
    leash_z_m: float = 0.3  # [m]
    leash_yaw_rad: float = 0.5  # [rad]
    approach_gain_1_s: float = 1.0  # [1/s] linear part of the GUIDED/SURFACE approach near the target
    guided_extrapolate_s: float = 1.0  # [s] a GUIDED setpoint is dead-reckoned with its η̇ this long
    surface_z_m: float = 0.0  # [m] NED z the SURFACE mode ascends to
    surface_rate_m_s: float = 0.2  # [m/s] ascent rate in SURFACE
    capture_on_release: bool = True  # stick back to centre → setpoint captured at the estimate
    stick_override: bool = True  # stick input in AUTO/GUIDED hands over to POSHOLD
    stick_override_threshold: float = 0.3  # [-] |stick| (after deadband) that counts as override
    blend_time_s: float = 0.5  # [s] advisory output blend after a mode change / arming
    require_centred_sticks: bool = True  # refuse arming with a stick off centre
    arming_modes: frozenset = frozenset({Mode.MANUAL, Mode.STABILIZE, Mode.ALT_HOLD, Mode.POSHOLD,
                                         Mode.GUIDED, Mode.AUTO})
    manual_modes: frozenset = frozenset({Mode.MANUAL, Mode.STABILIZE, Mode.ALT_HOLD, Mode.POSHOLD})
    allowed_sources: frozenset = frozenset({1, 255})  # MAVLink system ids that may arm / change mode
    dt_max_s: float = 0.1  # [s] a longer gap between ticks is integrated as this (no jumps)

    def __post_init__(self):
        for name in ("max_force_n", "max_moment_nm"):
            a = np.asarray(getattr(self, name), dtype=float)
            if a.shape != (3,) or not np.all(np.isfinite(a)) or np.any(a < 0):
                raise ConfigError(f"modes.{name}: expected 3 finite values ≥ 0, got {getattr(self, name)!r}")
            object.__setattr__(self, name, a.copy())
        positive = ("speed_xy_m_s", "speed_z_m_s", "yaw_rate_rad_s", "accel_xy_m_s2", "accel_z_m_s2",
                    "accel_yaw_rad_s2", "brake_xy_m_s2", "brake_z_m_s2", "brake_yaw_rad_s2", "level_rate_rad_s",
                    "level_accel_rad_s2", "leash_xy_m", "leash_z_m",
                    "leash_yaw_rad", "approach_gain_1_s", "surface_rate_m_s", "dt_max_s")
        for name in positive:
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"modes.{name} must be a finite number > 0, got {v!r}")
        for name in ("pilot_gain", "guided_extrapolate_s", "blend_time_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"modes.{name} must be a finite number ≥ 0, got {v!r}")
        if not 0 <= self.stick_deadband < 1:
            raise ConfigError(f"modes.stick_deadband must be in [0, 1), got {self.stick_deadband!r}")
        if not 0 < self.stick_override_threshold <= 1:
            raise ConfigError("modes.stick_override_threshold must be in (0, 1], "
                              f"got {self.stick_override_threshold!r}")
        if not math.isfinite(self.surface_z_m):
            raise ConfigError(f"modes.surface_z_m must be finite, got {self.surface_z_m!r}")
        for name in ("allowed_sources",):
            ids = getattr(self, name)
            if not all(isinstance(i, int) and 1 <= i <= 255 for i in ids):
                raise ConfigError(f"modes.{name}: system ids must be integers in 1..255, got {sorted(ids)!r}")

    # per-axis limit vectors, η order (cached; read-only)
    @cached_property
    def v_max(self) -> np.ndarray:
        return np.array([self.speed_xy_m_s, self.speed_xy_m_s, self.speed_z_m_s,
                         self.level_rate_rad_s, self.level_rate_rad_s, self.yaw_rate_rad_s])

    @cached_property
    def a_max(self) -> np.ndarray:
        return np.array([self.accel_xy_m_s2, self.accel_xy_m_s2, self.accel_z_m_s2,
                         self.level_accel_rad_s2, self.level_accel_rad_s2, self.accel_yaw_rad_s2])

    @cached_property
    def brake(self) -> np.ndarray:
        return np.array([self.brake_xy_m_s2, self.brake_xy_m_s2, self.brake_z_m_s2,
                         self.level_accel_rad_s2, self.level_accel_rad_s2, self.brake_yaw_rad_s2])

    @cached_property
    def leash(self) -> np.ndarray:
        return np.array([self.leash_xy_m, self.leash_xy_m, self.leash_z_m, math.inf, math.inf, self.leash_yaw_rad])


@dataclass(frozen=True)
class OperatorConfig:
    """The mode and failsafe settings of one ``config/operator/<name>.toml``."""

    source: str
    modes: ModeSettings
    failsafe: FailsafeSettings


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
        [-] 0..1 advisory cross-fade weight of the new output after ``mode_changed`` (reaches 1
        after ``blend_time_s``); τ = blend·τ_new + (1 − blend)·τ_at_change.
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
    sp_initialised: bool = False
    group_active: tuple[bool, bool, bool] = (False, False, False)  # horizontal, vertical, yaw sticks
    guided: Setpoint | None = None
    guided_t: float = 0.0
    gcs_seen: bool = False
    gcs_last_t: float | None = None
    onset: tuple = (None, None, None, None, None)  # condition start per failsafe (time), FAILSAFE_ORDER
    failsafe_bits: int = 0
    blend_t0: float = -math.inf
    surfaced: bool = False
    last_health: int = 0


FAILSAFE_ORDER = ("gcs", "pilot_input", "estimator", "thruster", "overrun")
_BIT = {"gcs": int(Failsafe.GCS), "pilot_input": int(Failsafe.PILOT_INPUT), "estimator": int(Failsafe.ESTIMATOR),
        "thruster": int(Failsafe.THRUSTER), "overrun": int(Failsafe.OVERRUN)}


def initial_state(settings: ModeSettings) -> ModeState:
    """Disarmed, in ``settings.initial_mode``."""
    return ModeState(mode=settings.initial_mode)


# --- small pure helpers ---------------------------------------------------------------------
def shape_sticks(axes, deadband: float, gain: float) -> np.ndarray:
    """Dead band with rescale, clip to ±1, then gain: a(|a|>d) = sign(a)(|a|−d)/(1−d)."""
    a = _clip(np.asarray(axes, dtype=float), -1.0, 1.0)
    mag = np.maximum(np.abs(a) - deadband, 0.0) / (1.0 - deadband)
    return np.sign(a) * mag * gain


def _clip(x, lo, hi):
    # np.minimum/np.maximum: the same as np.clip, several times cheaper on 6-vectors
    return np.minimum(np.maximum(x, lo), hi)


def _wrap_angles(p: np.ndarray) -> np.ndarray:
    """Copy of a 6-vector with its angle entries (3..5) wrapped to (−π, π]."""
    out = np.array(p, dtype=float)
    for i in (3, 4, 5):
        a = math.remainder(out[i], 2.0 * math.pi)  # in [−π, π]
        out[i] = math.pi if a == -math.pi else a
    return out


def _diff(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a − b per η axis, angles wrapped to (−π, π]."""
    return _wrap_angles(np.asarray(a, dtype=float) - np.asarray(b, dtype=float))


_wrap_pose = _wrap_angles


def rate_limited_step(p: np.ndarray, v: np.ndarray, v_cmd: np.ndarray, a_max: np.ndarray, dt: float):
    """One step of a velocity command through an acceleration limit.

    v⁺ = v + clip(v_cmd − v, −a dt, a dt);  p⁺ = p + ½(v + v⁺) dt  (trapezoidal, exact for const a).
    """
    dv = _clip(v_cmd - v, -a_max * dt, a_max * dt)
    v_new = v + dv
    return p + 0.5 * (v + v_new) * dt, v_new


def approach_velocity(err: np.ndarray, target_v: np.ndarray, v_max: np.ndarray, a_max: np.ndarray,
                      k: float) -> np.ndarray:
    """Velocity command toward a target: v = v_t + sign(e)·min(v_max, √(2 a |e|), k|e|).

    The square-root branch stops at the target with deceleration a; the linear branch near the
    target avoids chatter (a first-order approach with rate k).
    """
    mag = np.minimum(np.minimum(v_max, np.sqrt(2.0 * a_max * np.abs(err))), k * np.abs(err))
    return _clip(target_v + np.sign(err) * mag, -v_max - np.abs(target_v), v_max + np.abs(target_v))


def open_loop_wrench(settings: ModeSettings, mode: Mode, axes: np.ndarray) -> np.ndarray:
    """Body wrench [X, Y, Z, K, M, N] from shaped sticks (x, y, z, r) for the free axes of ``mode``."""
    x, y, z, r = axes
    f, m = settings.max_force_n, settings.max_moment_nm
    if mode == Mode.MANUAL:
        return np.array([x * f[0], y * f[1], z * f[2], 0.0, 0.0, r * m[2]])
    if mode == Mode.STABILIZE:
        return np.array([x * f[0], y * f[1], z * f[2], 0.0, 0.0, 0.0])
    if mode == Mode.ALT_HOLD:
        return np.array([x * f[0], y * f[1], 0.0, 0.0, 0.0, 0.0])
    return np.zeros(6)


# --- request checks -------------------------------------------------------------------------
def check_request(settings: ModeSettings, fs: FailsafeSettings, state: ModeState, request: OperatorRequest,
                  estimate_health: int | None = None) -> str | None:
    """Why ``request`` would be refused in ``state``, or None if it would be accepted.

    The same rules :func:`step` applies; the operator link calls this to answer COMMAND_ACK.
    """
    health = state.last_health if estimate_health is None else estimate_health
    if request.source not in settings.allowed_sources:
        return f"source sysid {request.source} is not allowed"
    if request.kind == OperatorRequest.DISARM:
        return None
    if request.kind == OperatorRequest.ARM:
        if state.armed:
            return None
        if health != HEALTH_OK:
            return "estimate unhealthy"
        blocking = [n for n in FAILSAFE_ORDER
                    if state.failsafe_bits & _BIT[n] and getattr(fs, n).action not in (Action.NONE, Action.WARN)]
        if blocking:
            return f"failsafe active: {', '.join(blocking)}"
        if state.mode not in settings.arming_modes:
            return f"arming not allowed in {state.mode.name}"
        if settings.require_centred_sticks and np.any(state.axes != 0.0):
            return "sticks not centred"
        return None
    if request.kind == OperatorRequest.SET_MODE:
        try:
            mode = Mode(request.mode)
        except ValueError:
            return f"unknown mode {request.mode}"
        if mode in NEEDS_ESTIMATE and not usable(health):
            return f"{mode.name} needs an estimate (it is bad)"
        return None
    return f"unknown request kind {request.kind}"


# --- the step -------------------------------------------------------------------------------
class _Tick:
    """Mutable working copy of one tick (internal to :func:`step`)."""

    def __init__(self, state: ModeState):
        self.s = {f: getattr(state, f) for f in ModeState.__dataclass_fields__}
        self.s["sp_p"] = np.array(state.sp_p, dtype=float)
        self.s["sp_v"] = np.array(state.sp_v, dtype=float)
        self.s["onset"] = list(state.onset)
        self.events: list[str] = []
        self.mode_changed = False

    def __getattr__(self, k):
        return self.__dict__["s"][k]

    def set(self, **kw):
        self.s.update(kw)

    def freeze(self) -> ModeState:
        s = dict(self.s)
        s["onset"] = tuple(s["onset"])
        return ModeState(**s)


def _enter_mode(w: _Tick, mode: Mode, t: float, eta: np.ndarray, why: str) -> None:
    if mode == w.mode:
        return
    w.events.append(f"mode {w.mode.name} -> {mode.name} ({why})")
    w.set(mode=mode, mode_t0=t, mode_entry_eta=eta.copy(), blend_t0=t, surfaced=False, guided=None,
          group_active=(False, False, False))
    w.mode_changed = True


def _disarm(w: _Tick, why: str) -> None:
    if w.armed:
        w.events.append(f"disarmed ({why})")
    w.set(armed=False, armed_t=None)


def step(settings: ModeSettings, fs: FailsafeSettings, state: ModeState, tick: TickInputs
         ) -> tuple[ModeState, ModeDecision]:
    """Advance the mode machine by one tick.

    Order: requests (take effect this tick) → operator inputs → failsafes (override requests, a
    disarm always wins) → stick override → setpoint shaping → decision.

    Parameters
    ----------
    settings, fs : ModeSettings, FailsafeSettings
    state : ModeState
        From :func:`initial_state` or the previous call.
    tick : TickInputs

    Returns
    -------
    (ModeState, ModeDecision)
    """
    t = float(tick.t)
    eta = np.asarray(tick.eta, dtype=float).reshape(6)
    eta_dot = np.zeros(6) if tick.eta_dot is None else np.asarray(tick.eta_dot, dtype=float).reshape(6)
    health = int(tick.estimate_health)
    if not np.all(np.isfinite(eta)):  # cannot come through the contract; treated as a diverged estimate
        eta = np.where(np.isfinite(eta), eta, np.asarray(state.sp_p, dtype=float))
        health = HEALTH_BAD
    eta_dot = np.where(np.isfinite(eta_dot), eta_dot, 0.0)
    w = _Tick(state)
    dt = 0.0 if state.last_t is None else min(max(t - state.last_t, 0.0), settings.dt_max_s)

    # 1. requests, in arrival order; they were made before this tick's stick samples were read,
    #    so the centred-stick check sees the sticks of the previous tick
    results: list[tuple[int, int, str | None]] = []
    for req in tick.requests:
        w.set(last_health=health)
        reason = check_request(settings, fs, w.freeze(), req, health)
        results.append((int(req.source), int(req.seq), reason))
        kind = {OperatorRequest.ARM: "arm", OperatorRequest.DISARM: "disarm",
                OperatorRequest.SET_MODE: "mode"}.get(req.kind, f"request {req.kind}")
        if reason is not None:
            w.events.append(f"{kind} refused: {reason}")
            continue
        if req.kind == OperatorRequest.DISARM:
            _disarm(w, f"request from sysid {req.source}")
        elif req.kind == OperatorRequest.ARM and not w.armed:
            w.set(armed=True, armed_t=t, blend_t0=t)
            w.mode_changed = True
            w.events.append(f"armed in {w.mode.name} (request from sysid {req.source})")
        elif req.kind == OperatorRequest.SET_MODE:
            _enter_mode(w, Mode(req.mode), t, eta, f"request from sysid {req.source}")

    # 2. operator sticks: the newest sample from an allowed source
    for inp in tick.operator_inputs:
        if inp.source in settings.allowed_sources:
            w.set(axes=shape_sticks(np.asarray(inp.axes, dtype=float).reshape(4), settings.stick_deadband,
                                    settings.pilot_gain), last_input_t=t)

    # 3. failsafes
    if tick.gcs_heartbeat_t is not None:
        w.set(gcs_seen=True, gcs_last_t=float(tick.gcs_heartbeat_t))
    full_mask = (1 << fs.thruster_count) - 1
    gcs_ref = None
    if w.gcs_seen:
        gcs_ref = w.gcs_last_t if w.armed_t is None else max(w.gcs_last_t, w.armed_t)
    pilot_ref = None
    if w.armed and w.mode in settings.manual_modes:
        pilot_ref = w.armed_t if w.last_input_t is None else max(w.last_input_t, w.armed_t)
    conditions = {
        # condition start time (or None when the condition does not hold)
        "gcs": gcs_ref if gcs_ref is not None and t - gcs_ref > fs.gcs.timeout_s else None,
        "pilot_input": pilot_ref if pilot_ref is not None and t - pilot_ref > fs.pilot_input.timeout_s else None,
        "estimator": (state.onset[2] if state.onset[2] is not None else t) if not usable(health) else None,
        "thruster": ((state.onset[3] if state.onset[3] is not None else t)
                     if (int(tick.thruster_healthy_mask) & full_mask) != full_mask else None),
        "overrun": t if int(tick.overrun_streak) >= fs.overrun.streak_ticks else None,
    }
    bits = 0
    rising: list[str] = []
    for i, name in enumerate(FAILSAFE_ORDER):
        rule = getattr(fs, name)
        start = conditions[name]
        w.onset[i] = start if name in ("estimator", "thruster") else None
        if start is None or rule.action == Action.NONE:
            if state.failsafe_bits & _BIT[name]:
                w.events.append(f"failsafe {name} cleared")
            continue
        timed = name in ("estimator", "thruster")
        if timed and t - start < rule.timeout_s:
            continue
        bits |= _BIT[name]
        if not state.failsafe_bits & _BIT[name]:
            rising.append(name)
    for name in rising:
        rule = getattr(fs, name)
        w.events.append(f"failsafe {name}: {rule.action.name.lower()}")
        if not w.armed or rule.action in (Action.WARN, Action.NEUTRAL):
            continue
        if rule.action == Action.DISARM:
            _disarm(w, f"failsafe {name}")
            continue
        target = _ACTION_MODE[rule.action]
        if target in NEEDS_ESTIMATE and not usable(health):
            _disarm(w, f"failsafe {name}: {target.name} needs an estimate (it is bad)")
        elif name == "estimator" and w.mode not in NEEDS_ESTIMATE:
            pass  # already in a mode that does not use the estimate
        else:
            _enter_mode(w, target, t, eta, f"failsafe {name}")
    w.set(failsafe_bits=bits)
    if bits & _BIT["pilot_input"]:
        w.set(axes=np.zeros(4))  # neutral sticks while the pilot is silent

    # 4. stick override of AUTO/GUIDED
    if (w.armed and settings.stick_override and w.mode in (Mode.AUTO, Mode.GUIDED)
            and np.max(np.abs(w.axes)) >= settings.stick_override_threshold):
        if usable(health):
            _enter_mode(w, Mode.POSHOLD, t, eta, "stick override")

    # 5. external setpoint (GUIDED only)
    if w.mode == Mode.GUIDED and tick.setpoint is not None:
        w.set(guided=tick.setpoint, guided_t=t)

    # 6. setpoint shaping
    held_prev = np.array(HELD_AXES[state.mode]) if (state.armed and state.sp_initialised) else np.zeros(6, bool)
    held = np.array(HELD_AXES[w.mode]) if w.armed else np.zeros(6, bool)
    p, v = w.sp_p, w.sp_v
    v_max = settings.v_max
    track = ~held | ~held_prev  # newly held axes start from the estimate
    if w.armed and w.mode == Mode.AUTO:
        track = np.ones(6, bool)
    p = np.where(track, eta, p)
    v = np.where(track, _clip(eta_dot, -v_max, v_max), v)
    reference = None
    source = "none"
    if w.armed and w.mode != Mode.AUTO and held.any():
        p, v, acc, groups = _shape(settings, w, p, v, eta, eta_dot, dt, t)
        p = _wrap_pose(p)
        ref_eta = np.where(held, p, eta)
        reference = ReferenceSample(ref_eta, np.where(held, v, 0.0), np.where(held, acc, 0.0))
        source = "setpoint" if w.mode == Mode.GUIDED else "hold"
        w.set(group_active=groups)
    elif w.armed and w.mode == Mode.AUTO:
        source = "trajectory"
    w.set(sp_p=p, sp_v=v, sp_initialised=True, last_t=t, last_health=health)

    if w.mode == Mode.SURFACE and w.armed and not w.surfaced and abs(p[2] - settings.surface_z_m) < 1e-3:
        w.set(surfaced=True)
        w.events.append("surfaced")

    # 7. decision
    if not w.armed:
        control = OFF
    elif held.any():
        control = CLOSED_LOOP
    else:
        control = OPEN_LOOP
    wrench = open_loop_wrench(settings, w.mode, w.axes) if w.armed else np.zeros(6)
    if settings.blend_time_s > 0 and math.isfinite(w.blend_t0):
        blend = min(max((t - w.blend_t0) / settings.blend_time_s, 0.0), 1.0)
    else:
        blend = 1.0
    decision = ModeDecision(
        t=t, armed=w.armed, mode=w.mode, control=control, wrench_body_open_loop=wrench,
        held=held.copy(), reference=reference, reference_source=source, mode_t0=w.mode_t0,
        mode_entry_eta=np.array(w.mode_entry_eta, dtype=float), mode_changed=w.mode_changed,
        blend=blend, failsafe_bits=int(bits), events=tuple(w.events), request_results=tuple(results),
    )
    return w.freeze(), decision


def _shape(settings: ModeSettings, w: _Tick, p: np.ndarray, v: np.ndarray, eta: np.ndarray,
           eta_dot: np.ndarray, dt: float, t: float):
    """Move the setpoint (p, v) of the held axes for one tick of the active mode.

    Returns the new p, v, the acceleration applied (|a| within the limits, also at a release
    capture, so η̈_d has no spike) and which stick groups are active.
    """
    p, v = p.copy(), v.copy()
    mode = w.mode
    x, y, z, r = w.axes
    v_max, a_max, leash, k = settings.v_max, settings.a_max, settings.leash, settings.approach_gain_1_s
    v_cmd = np.zeros(6)
    active = (False, False, False)
    if mode in (Mode.STABILIZE, Mode.ALT_HOLD, Mode.POSHOLD):
        # roll/pitch toward level
        err = _diff(np.zeros(6), p)
        v_cmd[3:5] = approach_velocity(err[3:5], np.zeros(2), v_max[3:5], a_max[3:5], k)[:]
        v_cmd[5] = r * settings.yaw_rate_rad_s
        active = (False, False, r != 0.0)
        if mode in (Mode.ALT_HOLD, Mode.POSHOLD):
            v_cmd[2] = z * settings.speed_z_m_s
            active = (False, z != 0.0, r != 0.0)
        if mode == Mode.POSHOLD:
            psi = eta[5]
            c, s = math.cos(psi), math.sin(psi)
            vn = np.array([c * x - s * y, s * x + c * y]) * settings.speed_xy_m_s
            n = float(np.hypot(*vn))
            if n > settings.speed_xy_m_s:
                vn *= settings.speed_xy_m_s / n
            v_cmd[0:2] = vn
            active = (x != 0.0 or y != 0.0, z != 0.0, r != 0.0)
    elif mode == Mode.SURFACE:
        target = p.copy()
        target[2] = settings.surface_z_m
        target[3:5] = 0.0
        err = _diff(target, p)
        vm = v_max.copy()
        vm[2] = settings.surface_rate_m_s
        v_cmd = approach_velocity(err, np.zeros(6), vm, a_max, k)
        v_cmd[[0, 1, 5]] = 0.0  # hold x, y, heading (decelerate to rest)
    elif mode == Mode.GUIDED:
        if w.guided is None:
            v_cmd = np.zeros(6)
        else:
            # dead-reckon the setpoint with its own rate for guided_extrapolate_s, then freeze it
            age = max(t - w.guided_t, 0.0)
            tv = np.asarray(w.guided.eta_dot, dtype=float)
            target = np.asarray(w.guided.eta, dtype=float) + tv * min(age, settings.guided_extrapolate_s)
            if age >= settings.guided_extrapolate_s:
                tv = np.zeros(6)
            err = _diff(target, p)
            v_cmd = approach_velocity(err, tv, v_max, a_max, k)
    a = a_max.copy()
    prev = w.group_active
    sticks = mode in (Mode.STABILIZE, Mode.ALT_HOLD, Mode.POSHOLD)
    for g, idx in enumerate(_GROUPS):
        if sticks and not active[g]:
            a[idx] = settings.brake[idx]  # centred stick: come to rest at the brake deceleration
        if sticks and prev[g] and not active[g] and settings.capture_on_release:
            # released: the setpoint is where the vehicle is, moving as it moves, then brakes
            p[idx] = eta[idx]
            v[idx] = _clip(eta_dot[idx], -v_max[idx], v_max[idx])
    p_new, v_new = rate_limited_step(p, v, v_cmd, a, dt)
    acc = (v_new - v) / dt if dt > 0 else np.zeros(6)  # the applied, limited acceleration (η̈_d)
    for g, idx in enumerate(_GROUPS):
        if active[g]:  # leash while a stick moves the setpoint
            d = _diff(p_new, eta)[idx]
            p_new[idx] = eta[idx] + _clip(d, -leash[idx], leash[idx])
    return p_new, v_new, acc, active


#: stick groups: horizontal (x, y sticks → η x, y), vertical (z → z), yaw (r → ψ)
_GROUPS = ([0, 1], [2], [5])


# --- stateful wrapper -----------------------------------------------------------------------
@dataclass
class TunableParameter:
    """One entry of the parameter table the operator link serves (name, value, range, apply)."""

    name: str
    value: float
    min: float
    max: float
    apply: Callable[[float], None] | None = None
    description: str = ""


class ModeMachine:
    """The state machine with its state held, for the control core and the operator link.

    Parameters
    ----------
    settings : ModeSettings
    failsafe : FailsafeSettings
    """

    def __init__(self, settings: ModeSettings | None = None, failsafe: FailsafeSettings | None = None):
        self.settings = settings or ModeSettings()
        self.failsafe = failsafe or FailsafeSettings()
        self.state = initial_state(self.settings)
        self.last: ModeDecision | None = None

    @classmethod
    def from_config(cls, cfg: OperatorConfig) -> "ModeMachine":
        return cls(cfg.modes, cfg.failsafe)

    def update(self, tick: TickInputs) -> ModeDecision:
        """Run one tick (see :func:`step`) and keep the new state."""
        self.state, self.last = step(self.settings, self.failsafe, self.state, tick)
        return self.last

    def check_request(self, request: OperatorRequest) -> str | None:
        """Reason ``request`` would be refused now (None: accepted); uses the last tick's health."""
        return check_request(self.settings, self.failsafe, self.state, request)

    # --- parameters (served over MAVLink by the operator link) ------------------------------
    def parameters(self) -> list[TunableParameter]:
        """Failsafe and stick settings as a live parameter table (ArduSub-like names)."""
        out: list[TunableParameter] = []
        codes = [a.value for a in Action]
        for pname, fsname in (("FS_GCS", "gcs"), ("FS_PILOT", "pilot_input"), ("FS_EKF", "estimator"),
                              ("FS_ESC", "thruster"), ("FS_OVR", "overrun")):
            rule = getattr(self.failsafe, fsname)
            out.append(TunableParameter(f"{pname}_ACTION", float(rule.action), min(codes), max(codes),
                                        self._fs_setter(fsname, "action"), f"failsafe {fsname} action code"))
            if fsname == "overrun":
                out.append(TunableParameter("FS_OVR_STREAK", float(rule.streak_ticks), 1.0, 100000.0,
                                            self._fs_setter(fsname, "streak_ticks"), "[ticks] overrun streak"))
            else:
                out.append(TunableParameter(f"{pname}_TIMEOUT", float(rule.timeout_s), 0.0, 120.0,
                                            self._fs_setter(fsname, "timeout_s"), f"[s] failsafe {fsname} timeout"))
        for name, attr, lo, hi in (("PILOT_SPEED_XY", "speed_xy_m_s", 0.01, 2.0),
                                   ("PILOT_SPEED_Z", "speed_z_m_s", 0.01, 2.0),
                                   ("PILOT_YAW_RATE", "yaw_rate_rad_s", 0.01, 3.0),
                                   ("PILOT_ACCEL_XY", "accel_xy_m_s2", 0.01, 5.0),
                                   ("PILOT_ACCEL_Z", "accel_z_m_s2", 0.01, 5.0),
                                   ("PILOT_GAIN", "pilot_gain", 0.0, 1.0),
                                   ("SURFACE_RATE", "surface_rate_m_s", 0.01, 1.0)):
            out.append(TunableParameter(name, float(getattr(self.settings, attr)), lo, hi,
                                        self._mode_setter(attr), attr))
        return out

    def _fs_setter(self, fsname: str, attr: str):
        def apply(value: float) -> None:
            rule = getattr(self.failsafe, fsname)
            if attr in ("action", "streak_ticks"):
                if value != int(value):
                    raise ValueError(f"{fsname} {attr} must be an integer, got {value}")
                value = Action(int(value)) if attr == "action" else int(value)
            self.failsafe = replace(self.failsafe, **{fsname: replace(rule, **{attr: value})})
        return apply

    def _mode_setter(self, attr: str):
        def apply(value: float) -> None:
            self.settings = replace(self.settings, **{attr: float(value)})
        return apply


# --- configuration --------------------------------------------------------------------------
def _action(sec: Section, key: str, default: Action) -> Action:
    raw = sec.string(key, default.name.lower())
    try:
        return Action[raw.upper()]
    except KeyError:
        names = ", ".join(a.name.lower() for a in Action)
        raise ConfigError(f"{sec.label}: {sec.path}.{key}: {raw!r} is not one of {names}") from None


def _mode(sec: Section, key: str, default: Mode) -> Mode:
    raw = sec.string(key, default.name)
    try:
        return Mode[raw.upper()]
    except KeyError:
        names = ", ".join(m.name for m in Mode)
        raise ConfigError(f"{sec.label}: {sec.path}.{key}: {raw!r} is not one of {names}") from None


def _modes_list(sec: Section, key: str, default: frozenset) -> frozenset:
    raw = sec.raw(key, None)
    if raw is None:
        return default
    if not isinstance(raw, list) or not all(isinstance(x, str) for x in raw):
        raise ConfigError(f"{sec.label}: {sec.path}.{key}: expected a list of mode names, got {raw!r}")
    out = set()
    for x in raw:
        try:
            out.add(Mode[x.upper()])
        except KeyError:
            raise ConfigError(f"{sec.label}: {sec.path}.{key}: unknown mode {x!r}") from None
    return frozenset(out)


def _sysids(sec: Section, key: str, default) -> frozenset:
    raw = sec.raw(key, list(default))
    if not isinstance(raw, list) or not all(isinstance(i, int) and not isinstance(i, bool) and 1 <= i <= 255
                                            for i in raw):
        raise ConfigError(f"{sec.label}: {sec.path}.{key}: expected system ids in 1..255, got {raw!r}")
    return frozenset(raw)


_MODE_KEYS = frozenset({
    "initial_mode", "max_force_N", "max_moment_Nm", "arming_modes", "manual_modes", "pilot_gain", "stick_deadband",
    "speed_xy_m_s", "speed_z_m_s", "yaw_rate_rad_s", "accel_xy_m_s2", "accel_z_m_s2", "accel_yaw_rad_s2",
    "brake_xy_m_s2", "brake_z_m_s2", "brake_yaw_rad_s2", "level_rate_rad_s", "level_accel_rad_s2", "leash_xy_m",
    "leash_z_m", "leash_yaw_rad", "approach_gain_1_s",
    "guided_extrapolate_s", "surface_z_m", "surface_rate_m_s", "stick_override_threshold", "blend_time_s",
    "dt_max_s", "capture_on_release", "stick_override", "require_centred_sticks"})
_FAILSAFE_KEYS = {"gcs": {"timeout_s", "action"}, "pilot_input": {"timeout_s", "action"},
                  "estimator": {"timeout_s", "action"}, "thruster": {"timeout_s", "action", "count"},
                  "overrun": {"streak_ticks", "action"}}


def _check_keys(sec: Section, known) -> None:
    unknown = sorted(set(sec.data) - set(known))
    if unknown:
        raise ConfigError(f"{sec.label}: [{sec.path}] unknown key(s) {', '.join(unknown)}; "
                          f"known: {', '.join(sorted(known))}")


def mode_settings_from(root: Section) -> tuple[ModeSettings, FailsafeSettings]:
    """Read ``[modes]``, ``[failsafe.*]`` and the allow-list of ``[operator]`` from a parsed file.

    Unknown keys are errors (a misspelt timeout must not silently fall back to its default).
    """
    d = ModeSettings()
    m = root.section("modes", required=False)
    _check_keys(m, _MODE_KEYS)
    _check_keys(root.section("failsafe", required=False), _FAILSAFE_KEYS)
    for name, keys in _FAILSAFE_KEYS.items():
        _check_keys(root.section("failsafe", required=False).section(name, required=False), keys)
    op = root.section("operator", required=False)
    vehicle_sysid = int(op.number("sysid", 1, lo=1, hi=255))
    gcs = _sysids(op, "gcs_sysids", [255])
    kw = dict(
        initial_mode=_mode(m, "initial_mode", d.initial_mode),
        max_force_n=m.array("max_force_N", (3,), default=d.max_force_n.tolist(), lo=0.0),
        max_moment_nm=m.array("max_moment_Nm", (3,), default=d.max_moment_nm.tolist(), lo=0.0),
        arming_modes=_modes_list(m, "arming_modes", d.arming_modes),
        manual_modes=_modes_list(m, "manual_modes", d.manual_modes),
        allowed_sources=frozenset(gcs | {vehicle_sysid}),
    )
    for attr in ("pilot_gain", "stick_deadband", "speed_xy_m_s", "speed_z_m_s", "yaw_rate_rad_s", "accel_xy_m_s2",
                 "accel_z_m_s2", "accel_yaw_rad_s2", "brake_xy_m_s2", "brake_z_m_s2", "brake_yaw_rad_s2",
                 "level_rate_rad_s", "level_accel_rad_s2", "leash_xy_m",
                 "leash_z_m", "leash_yaw_rad", "approach_gain_1_s", "guided_extrapolate_s", "surface_z_m",
                 "surface_rate_m_s", "stick_override_threshold", "blend_time_s", "dt_max_s"):
        kw[attr] = m.number(attr, getattr(d, attr)) if m.has(attr) else getattr(d, attr)
    for attr in ("capture_on_release", "stick_override", "require_centred_sticks"):
        kw[attr] = m.boolean(attr, getattr(d, attr)) if m.has(attr) else getattr(d, attr)
    try:
        modes = ModeSettings(**kw)
    except ConfigError as exc:
        raise ConfigError(f"{root.label}: {exc}") from None

    dfs = FailsafeSettings()
    f = root.section("failsafe", required=False)
    rules = {}
    for name in ("gcs", "pilot_input", "estimator", "thruster"):
        sec = f.section(name, required=False)
        drule = getattr(dfs, name)
        rules[name] = FailsafeRule(sec.number("timeout_s", drule.timeout_s, lo=0.0),
                                   _action(sec, "action", drule.action))
    osec = f.section("overrun", required=False)
    streak = osec.number("streak_ticks", dfs.overrun.streak_ticks, lo=1)
    if streak != int(streak):
        raise ConfigError(f"{root.label}: failsafe.overrun.streak_ticks must be an integer, got {streak}")
    rules["overrun"] = OverrunRule(int(streak), _action(osec, "action", dfs.overrun.action))
    count = f.section("thruster", required=False).number("count", dfs.thruster_count, lo=1, hi=16)
    try:
        failsafe = FailsafeSettings(**rules, thruster_count=int(count))
    except ConfigError as exc:
        raise ConfigError(f"{root.label}: {exc}") from None
    return modes, failsafe


def load_operator_config(name_or_path: str | Path = "default") -> OperatorConfig:
    """Load ``config/operator/<name>.toml`` (or a file path): the mode and failsafe settings.

    Raises
    ------
    ConfigError
        Naming the file, the dotted field and the offending value.
    """
    label, text = find_config(name_or_path, "operator")
    root = Section(parse_toml(label, text), "", label)
    modes, failsafe = mode_settings_from(root)
    return OperatorConfig(label, modes, failsafe)
