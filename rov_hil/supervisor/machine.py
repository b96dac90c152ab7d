"""The mode machine: one pure step per tick (requests → sticks → failsafes → override → setpoint →
decision) and :class:`ModeMachine`, which holds its state for the control core."""

from __future__ import annotations

import math

import numpy as np

from rov_hil.contract.messages import OperatorRequest
from rov_hil.estimation.health import HEALTH_BAD, usable
from rov_hil.supervisor.arming import check_request
from rov_hil.supervisor.config import FailsafeSettings, ModeSettings, OperatorConfig
from rov_hil.supervisor.failsafe import evaluate_failsafes
from rov_hil.supervisor.setpoint import clip, open_loop_wrench, shape_setpoint, shape_sticks, wrap_pose
from rov_hil.control.reference import ReferenceSample
from rov_hil.supervisor.types import (ACTION_MODE, CLOSED_LOOP, FAILSAFE_BIT, HELD_AXES, NEEDS_ESTIMATE, OFF,
                                      OPEN_LOOP, Action, Mode, ModeDecision, ModeState, TickInputs)

def initial_state(settings: ModeSettings) -> ModeState:
    """Disarmed, in ``settings.initial_mode``."""
    return ModeState(mode=settings.initial_mode)




class Working:
    """Mutable working copy of one tick (internal to :func:`step`)."""

    def __init__(self, state: ModeState):
        self.s = {f: getattr(state, f) for f in ModeState.__dataclass_fields__}
        self.s["sp_p"] = np.array(state.sp_p, dtype=float)
        self.s["sp_v"] = np.array(state.sp_v, dtype=float)
        self.s["sp_a"] = np.array(state.sp_a, dtype=float)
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


def enter_mode(w: Working, mode: Mode, t: float, eta: np.ndarray, why: str) -> None:
    if mode == w.mode:
        return
    w.events.append(f"mode {w.mode.name} -> {mode.name} ({why})")
    w.set(mode=mode, mode_t0=t, mode_entry_eta=eta.copy(), blend_t0=t, surfaced=False, guided=None,
          group_active=(False, False, False))
    w.mode_changed = True


def disarm(w: Working, why: str) -> None:
    if w.armed:
        w.events.append(f"disarmed ({why})")
    w.set(armed=False, armed_t=None)


def latch_leak(w: Working, readings, t: float) -> None:
    """Latch a leak: the first wet reading's tick time, and every probe that ever reported water.

    A dry reading, or no reading at all (a silent or absent detector), never clears the latch and
    never sets it.
    """
    for reading in readings:
        mask = int(reading.wet_mask)
        if mask:
            w.set(leak_t=t if w.leak_t is None else w.leak_t, leak_mask=w.leak_mask | mask)


def leak_probes(w: Working) -> str:
    """`` (probes 0,2 wet)``: the probes that reported water, for the failsafe's event."""
    probes = [str(i) for i in range(8) if w.leak_mask >> i & 1]
    return f" (probe{'s' if len(probes) > 1 else ''} {','.join(probes)} wet)"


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
    w = Working(state)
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
            disarm(w, f"request from sysid {req.source}")
        elif req.kind == OperatorRequest.ARM and not w.armed:
            w.set(armed=True, armed_t=t, blend_t0=t)
            w.mode_changed = True
            w.events.append(f"armed in {w.mode.name} (request from sysid {req.source})")
        elif req.kind == OperatorRequest.SET_MODE:
            enter_mode(w, Mode(req.mode), t, eta, f"request from sysid {req.source}")

    # 2. operator sticks: the newest sample from an allowed source
    for inp in tick.operator_inputs:
        if inp.source in settings.allowed_sources:
            w.set(axes=shape_sticks(np.asarray(inp.axes, dtype=float).reshape(4), settings.stick_deadband,
                                    settings.pilot_gain), last_input_t=t)

    # 3. failsafes: which ones hold (failsafe.py), then their actions on the rising edge
    if tick.gcs_heartbeat_t is not None:
        w.set(gcs_seen=True, gcs_last_t=float(tick.gcs_heartbeat_t))
    latch_leak(w, tick.leak, t)
    bits, rising, onset, cleared = evaluate_failsafes(settings, fs, state, w, tick, health)
    w.onset[:] = onset
    w.events.extend(f"failsafe {name} cleared" for name in cleared)
    for name in rising:
        rule = getattr(fs, name)
        w.events.append(f"failsafe {name}: {rule.action.name.lower()}{leak_probes(w) if name == 'leak' else ''}")
        if not w.armed or rule.action in (Action.WARN, Action.NEUTRAL):
            continue
        if rule.action == Action.DISARM:
            disarm(w, f"failsafe {name}")
            continue
        target = ACTION_MODE[rule.action]
        if (name != "leak" and target != Mode.MANUAL and w.mode == Mode.SURFACE and bits & FAILSAFE_BIT["leak"]
                and fs.leak.action == Action.SURFACE):
            w.events.append(f"failsafe {name}: SURFACE kept (leak)")  # a hold mode would stop the ascent
            continue
        if target in NEEDS_ESTIMATE and not usable(health):
            disarm(w, f"failsafe {name}: {target.name} needs an estimate (it is bad)")
        elif name == "estimator" and w.mode not in NEEDS_ESTIMATE:
            pass  # already in a mode that does not use the estimate
        else:
            enter_mode(w, target, t, eta, f"failsafe {name}")
    w.set(failsafe_bits=bits)
    if bits & FAILSAFE_BIT["pilot_input"]:
        w.set(axes=np.zeros(4))  # neutral sticks while the pilot is silent

    # 4. stick override of AUTO/GUIDED
    if (w.armed and settings.stick_override and w.mode in (Mode.AUTO, Mode.GUIDED)
            and np.max(np.abs(w.axes)) >= settings.stick_override_threshold):
        if usable(health):
            enter_mode(w, Mode.POSHOLD, t, eta, "stick override")

    # 5. external setpoint (GUIDED only)
    if w.mode == Mode.GUIDED and tick.setpoint is not None:
        w.set(guided=tick.setpoint, guided_t=t)

    # 6. setpoint shaping
    held_prev = np.array(HELD_AXES[state.mode]) if (state.armed and state.sp_initialised) else np.zeros(6, bool)
    held = np.array(HELD_AXES[w.mode]) if w.armed else np.zeros(6, bool)
    p, v, a = w.sp_p, w.sp_v, w.sp_a
    v_max = settings.v_max
    track = ~held | ~held_prev  # newly held axes start from the estimate
    if w.armed and w.mode == Mode.AUTO:
        track = np.ones(6, bool)
    p = np.where(track, eta, p)
    v = np.where(track, clip(eta_dot, -v_max, v_max), v)
    a = np.where(track, 0.0, a)
    reference = None
    source = "none"
    if w.armed and w.mode != Mode.AUTO and held.any():
        p, v, a, groups = shape_setpoint(settings, w, p, v, a, eta, eta_dot, dt, t)
        p = wrap_pose(p)
        ref_eta = np.where(held, p, eta)
        reference = ReferenceSample(ref_eta, np.where(held, v, 0.0), np.where(held, a, 0.0))
        source = "setpoint" if w.mode == Mode.GUIDED else "hold"
        w.set(group_active=groups)
    elif w.armed and w.mode == Mode.AUTO:
        source = "trajectory"
    w.set(sp_p=p, sp_v=v, sp_a=a, sp_initialised=True, last_t=t, last_health=health)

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
        blend=blend, blend_start=settings.blend_time_s > 0 and w.blend_t0 == t, failsafe_bits=int(bits),
        events=tuple(w.events), request_results=tuple(results),
    )
    return w.freeze(), decision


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
