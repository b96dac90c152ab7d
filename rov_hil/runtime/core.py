"""The control core: estimate → (mode logic) → control → allocate → thruster commands, one tick.

It knows nothing about hardware or transport: the loop hands it an :class:`~rov_hil.runtime.inputs.Inputs`
and gets a :class:`~rov_hil.runtime.inputs.TickOutput` (ros2_control's ``update``). Safety policy
lives here, in one place:

* disarmed → every output neutral;
* estimate bad (diverged, or a sensor gone past its bad timeout) → outputs neutral, event raised,
  never acting on old data; a *degraded* estimate (a sensor late or missing, not yet past its bad
  timeout) coasts on the filter's prediction and control continues, counted and flagged in the
  published health (:mod:`rov_hil.estimation.health`);
* a non-finite or failed controller output → outputs neutral, counted (no thrust spike);
* a thruster reported unhealthy → its column leaves the allocation and the rest re-solve; every
  thruster reported failed (their driver is gone) → outputs neutral, counted;
* a thruster found pushing backwards by the residual check (:mod:`rov_hil.allocation.isolation`,
  ``[control.isolation]``) → failed as if its ESC had reported it, counted with its time.

With a mode machine (:class:`rov_hil.supervisor.ModeMachine`, operator link in the loop) arming,
the mode and the reference come from its :class:`~rov_hil.supervisor.ModeDecision` each tick:
``off`` → neutral; ``open_loop`` → the operator's body wrench (MANUAL); ``closed_loop`` → the
controller on the held axes (its body-wrench components of the free axes dropped, which is exact
for the level attitude STABILIZE and ALT_HOLD keep) plus the operator's wrench on the free ones.
AUTO follows the core's scenario reference, started at mode entry from where the vehicle was.
Without a mode machine (``rov-hil sim``) the core is in AUTO and armed by :meth:`ControlCore.arm`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from rov_hil.allocation.allocator import Allocator
from rov_hil.allocation.isolation import IsolationSettings, ThrusterIsolation
from rov_hil.allocation.effectiveness import effectiveness_matrix
from rov_hil.config import VehicleConfig
from rov_hil.contract.messages import ControlStatus, Estimate, ThrusterCommand
from rov_hil.supervisor import TickInputs
from rov_hil.control.reference import StationKeeping
from rov_hil.kinematics import jacobian
from rov_hil.errors import ConfigError
from rov_hil.estimation.health import HEALTH_OK, usable
from rov_hil.estimation.state import EstimateState
from rov_hil.model import VehicleModel
from rov_hil.runtime.inputs import Inputs, TickOutput


@dataclass
class CoreCounters:
    """Things the core refused to act on, by reason."""

    controller_faults: int = 0
    unhealthy_ticks: int = 0  # armed, estimate bad: thrusters neutral
    degraded_ticks: int = 0  # estimate degraded (coasting): control went on
    no_thruster_ticks: int = 0  # armed, every thruster reported failed: outputs neutral
    reallocations: int = 0
    slew_limited_ticks: int = 0  # armed, some thruster's force change was cut to thrust_slew_n_s
    dropped_inputs: dict = field(default_factory=dict)
    isolations: list = field(default_factory=list)  # [(t, thruster, δ̂)] thrusters found reversed and dropped


def slew_limit(u: list, last: list, step: float) -> list | None:
    """Each |u_i| limited to |last_i| + step where u_i keeps the sign of last_i, else to step;
    None when no thruster is cut (the common tick: nothing to copy).

    Python floats: at eight thrusters numpy's per-call cost dominates (the array form,
    sign(u)·min(|u|, lim) with lim = where(u·last > 0, |last| + step, step), is the tests' oracle).
    """
    out, cut = [], False
    for x, y in zip(u, last):
        lim = abs(y) + step if x * y > 0.0 else step
        if abs(x) > lim:
            x, cut = (lim if x > 0.0 else -lim), True
        out.append(x)
    return out if cut else None


class ControlCore:
    """One vehicle's control pipeline.

    Parameters
    ----------
    vehicle : VehicleConfig
    controller : object
        ``update(t, dt, eta, nu, ref, saturated) -> ControlOutput`` (asmc / smc / pid).
    reference : object
        ``sample(t) -> ReferenceSample``.
    estimator : object
        ``step(t, arm, imu, depth, truth=None) -> EstimateState``.
    """

    def __init__(self, vehicle: VehicleConfig, controller, reference, estimator, modes=None,
                 trajectory_factory=None):
        self.vehicle = vehicle
        self.controller = controller
        self.reference = reference
        self.estimator = estimator
        self.modes = modes
        # AUTO under a mode machine: start(eta0) -> reference with sample(t - t0)
        self.trajectory_factory = trajectory_factory
        self._auto_ref: Any = None  # a reference: sample(t - t0)
        self._auto_t0 = 0.0
        th = vehicle.thrusters
        self.thrust_map = th.thrust_map
        self.B = effectiveness_matrix(th.positions, th.axes)
        self.thrust_map.force_to_normalized(np.zeros(self.B.shape[1]))  # its compiled map loaded now, not on a tick
        self.allocator = Allocator(self.B, th.f_min, th.f_max, vehicle.allocation_weights, vehicle.priority_groups)
        self.armed = False
        self.mode = 3  # ArduSub AUTO: follow the scenario reference
        self.counters = CoreCounters()
        self._saturated = False
        self._seq = 0
        self._n = th.count
        self._any_healthy = True  # the newest thruster status reports at least one healthy thruster
        self._reported_mask = (1 << self._n) - 1  # the newest thruster status's healthy_mask
        iso = IsolationSettings.from_section(vehicle.section("control.isolation", required=False))
        self.isolation = ThrusterIsolation(iso, VehicleModel(vehicle.params), self.B, th.time_constant) \
            if iso.enabled else None
        self._held_neutral = False  # the last tick was armed with the thrusters held neutral by the core
        self._ramp_t0: float | None = None  # thrust blends from _ramp_from to the controller's from this time
        self._ramp_s = vehicle.resume_ramp_s  # [s] over this long
        self._zeros = np.zeros(self._n)  # never written: the neutral force, without an allocation per tick
        self._ramp_from = self._zeros
        self._last_u = self._zeros  # [N] the force commanded last tick
        self._resets = 0  # the estimator's re-initialisations seen so far
        self.last: dict | None = None  # the last tick's details for recorders

    def arm(self) -> None:
        self.armed = True

    def disarm(self) -> None:
        self.armed = False

    @property
    def healthy_mask(self) -> int:
        """Bit i set: thruster i in use (reported healthy and not isolated)."""
        return self._reported_mask & ~(self.isolation.failed_mask if self.isolation is not None else 0)

    def _update_health(self, inputs: Inputs, events: list) -> None:
        st = inputs.thruster_status
        if st is None or int(st.healthy_mask) == self._reported_mask:
            return  # nothing new: the allocation already follows this mask
        self._reported_mask = int(st.healthy_mask)
        self._apply_health(events)

    def _apply_health(self, events: list) -> None:
        bits = self.healthy_mask
        mask = np.array([(bits >> i) & 1 for i in range(self._n)], dtype=bool)
        self._any_healthy = bool(mask.any())
        if not self._any_healthy:
            return  # nothing to allocate to: update() commands neutral while it lasts
        try:
            if self.allocator.set_healthy(mask):
                self.counters.reallocations += 1
                events.append(f"thrusters healthy {np.flatnonzero(mask).tolist()}: reallocated")
        except ConfigError as exc:
            events.append(f"cannot reallocate: {exc}")

    def update(self, t: float, dt: float, inputs: Inputs) -> TickOutput:
        """One control tick at time t [s] with period dt [s]."""
        events: list[str] = []
        for k, v in inputs.dropped.items():
            self.counters.dropped_inputs[k] = self.counters.dropped_inputs.get(k, 0) + v
        self._update_health(inputs, events)
        est = self.estimator.step(t, inputs.arm, inputs.imu, inputs.depth, truth=inputs.truth)
        n = self._n
        u = np.zeros(n)
        tau_v = np.zeros(6)
        unalloc = np.zeros(6)
        s = np.zeros(6)
        rho = getattr(self.controller, "rho", None)
        decision = None
        open_loop = None
        held = None
        if self.modes is None:
            ref = self.reference.sample(t)
            active = self.armed
        else:
            decision, ref = self._decide(t, est, inputs)
            events.extend(decision.events)
            self.armed = decision.armed
            self.mode = int(decision.mode)
            active = decision.armed and decision.control != "off"
            if decision.control == "open_loop":
                open_loop = decision.wrench_body_open_loop
            elif decision.control == "closed_loop" and not np.all(decision.held):
                open_loop = decision.wrench_body_open_loop
                held = np.asarray(decision.held, dtype=bool)
        needs_estimate = open_loop is None or held is not None
        if active and needs_estimate and not usable(est.health):
            self.counters.unhealthy_ticks += 1
            active = False
            events.append("estimate bad: thrusters neutral")
        elif est.health != HEALTH_OK:
            self.counters.degraded_ticks += 1
        if active and not self._any_healthy:
            self.counters.no_thruster_ticks += 1
            active = False
            events.append("every thruster reported failed: thrusters neutral")
        if active:
            try:
                if open_loop is not None and held is None:
                    wrench = np.asarray(open_loop, dtype=float)  # MANUAL: no feedback
                    s = np.zeros(6)
                else:
                    out = self.controller.update(t, dt, est.eta, est.nu, ref, saturated=self._saturated)
                    wrench, s, rho = out.tau_v, out.s, out.rho
                    if held is not None:
                        wrench = np.where(held, wrench, 0.0) + open_loop
                if not np.isfinite(wrench).all():
                    raise FloatingPointError(f"non-finite wrench {wrench}")
                alloc = self.allocator.allocate(wrench)
                u, tau_v, unalloc = alloc.u, wrench, alloc.unallocated
                self._saturated = alloc.saturated
            except (ArithmeticError, ValueError) as exc:  # singular attitude, non-finite numbers
                self.counters.controller_faults += 1
                events.append(f"controller fault ({exc}): thrusters neutral")
                u = np.zeros(n)
                active = False  # neutral at once (never slewed), and blended back in after it
        u = self._ramp(t, dt, u, active, decision is not None and decision.blend_start)
        u = self._slew(dt, u, active)
        if self.isolation is not None:
            self._isolate(t, dt, est, u, active, events)
        normalized = self.thrust_map.force_to_normalized(u) if active else np.zeros(n)
        self._seq += 1
        cmd = ThrusterCommand(seq=self._seq, t_sample=t, t_publish=t, armed=int(active), normalized=normalized, force=u)
        estimate = Estimate(seq=self._seq, t_sample=t, t_publish=t, eta=est.eta, nu=est.nu, sigma_eta=est.sigma_eta,
                            health=est.health, sensor_flags=est.sensor_flags, sensor_age=est.sensor_age)
        rho_arr = np.zeros(3) if rho is None else np.asarray(rho)
        # ‖s‖ as np.linalg.norm takes it for a 1-D array: sqrt(s·s), without its dispatch
        status = ControlStatus(seq=self._seq, t_sample=t, t_publish=t, mode=self.mode, armed=int(self.armed),
                               rho=rho_arr, s_norm=math.sqrt(s.dot(s)), tau=tau_v, unallocated=unalloc,
                               ticks=self._seq, failsafe=0 if decision is None else int(decision.failsafe_bits))
        self.last = {"est": est, "rho": rho, "s": s}
        return TickOutput(command=cmd, estimate=estimate, status=status, reference=ref, events=events,
                          decision=decision, request_results=() if decision is None else decision.request_results,
                          saturated=self._saturated and active)

    def _ramp(self, t: float, dt: float, u: np.ndarray, active: bool, blend_start: bool = False) -> np.ndarray:
        """Blend the thrust in where the controller's would jump.

        Three events make it jump: the core held the thrusters neutral while armed (a bad estimate:
        the vehicle drifted, and the first good tick would command the whole correction at once),
        the estimator re-initialised its pose (the estimate jumped to where a persistently
        rejected sensor says the vehicle is), and the mode machine started its blend (a mode
        change or an arming: a new reference and a reset controller, a failsafe's SURFACE, a
        pilot's MANUAL; a released stick: the setpoint captured where the vehicle is). From the
        event's tick on, the command goes linearly, in steps of dt, from the force before it (zero
        after a neutral stretch or when arming) to the controller's, over ``resume_ramp_s`` for the
        first two and the mode machine's ``blend_time_s`` for its blend, so no thruster gets a step
        the ESCs and the frame would feel. Disarming is never blended: disarmed is zero thrust at once.
        A thruster the residual check isolates starts the same blend (:meth:`_isolate`), from the
        force before without that thruster.
        """
        resets = int(getattr(self.estimator, "reacquisitions", 0))
        jumped, self._resets = resets != self._resets, resets
        if active:
            if (self._held_neutral or jumped) and self.vehicle.resume_ramp_s > 0:
                self._start_ramp(t, self.vehicle.resume_ramp_s)
            if blend_start:
                self._start_ramp(t, self.modes.settings.blend_time_s)
        self._held_neutral = self.armed and not active
        if active and self._ramp_t0 is not None:
            k = (t - self._ramp_t0 + dt) / self._ramp_s  # the event's tick is the first step
            if k >= 1.0:
                self._ramp_t0 = None
            else:
                u = self._ramp_from + max(k, 0.0) * (u - self._ramp_from)
        return u

    def _slew(self, dt: float, u: np.ndarray, active: bool) -> np.ndarray:
        """Limit the rise of each thruster's |force| to ``thrust_slew_n_s``·dt a tick while armed.

        The blend covers the events the core knows of; this covers the rest: the first tick after
        the host stalled the loop, an estimate that jumped after lost samples. Only rises are
        limited (a force that changes sign starts again from zero); a fall toward zero is never
        delayed, so neutral (a failsafe's centred sticks, a failed or isolated thruster, disarmed)
        is zero thrust at once. Where it cuts, the tick counts as saturated, so the controller's
        adaptation does not wind up on thrust it did not get.
        """
        if active:
            limited = slew_limit(u.tolist(), self._last_u.tolist(), self.vehicle.thrust_slew_n_s * dt)
            if limited is not None:
                u = np.array(limited)
                self.counters.slew_limited_ticks += 1
                self._saturated = True
        self._last_u = u if active else self._zeros
        return u

    def _start_ramp(self, t: float, length_s: float) -> None:
        """Blend from the force commanded last tick (zero after a neutral stretch) over ``length_s``."""
        self._ramp_t0, self._ramp_s = t, length_s
        self._ramp_from = self._zeros if self._held_neutral else self._last_u

    def _isolate(self, t: float, dt: float, est: EstimateState, u: np.ndarray, active: bool, events: list) -> None:
        """Tick the reversed-thruster check on the thrust commanded this tick; a thruster it finds
        leaves the allocation from the next tick on, as a failure its ESC reported would."""
        iso = self.isolation
        assert iso is not None  # called only with the check configured
        if not active or not usable(est.health):
            if iso.state.started:
                iso.reset()  # neutral or no estimate: what came before says nothing of what follows
            return
        k = iso.update(dt, est.eta, est.nu, u, self.allocator.healthy)
        if k is None:
            return
        gain = float(iso.state.gains[k])
        self.counters.isolations.append((float(t), k, round(gain, 3)))
        events.append(f"thruster {k} pushes backwards (gain error {gain:.2f}): isolated")
        iso.reset()
        self._apply_health(events)
        if self.vehicle.resume_ramp_s > 0:  # the others take its share: blend as after an estimate reset
            self._start_ramp(t + dt, self.vehicle.resume_ramp_s)  # from the next tick on
            self._ramp_from = np.where(self.allocator.healthy, self._ramp_from, 0.0)

    def _decide(self, t: float, est: EstimateState, inputs: Inputs):
        """Run the mode machine; returns the decision and the reference to track (or None)."""
        try:
            eta_dot = jacobian(est.eta) @ est.nu
        except ArithmeticError:
            eta_dot = None
        mask = self.healthy_mask  # the newest status, less what the residual check isolated
        d = self.modes.update(TickInputs(
            t=t, eta=est.eta, estimate_health=est.health, eta_dot=eta_dot,
            operator_inputs=inputs.operator_input, requests=inputs.operator_requests, setpoint=inputs.setpoint,
            gcs_heartbeat_t=inputs.gcs_heartbeat_t, thruster_healthy_mask=mask, overrun_streak=inputs.overrun_streak,
            leak=inputs.leak,
        ))
        ref = d.reference
        if d.control == "closed_loop" and d.reference_source == "trajectory":
            if d.mode_changed or self._auto_ref is None:
                start = np.asarray(d.mode_entry_eta, dtype=float)
                self._auto_ref = self.trajectory_factory(start) if self.trajectory_factory else None
                self._auto_t0 = d.mode_t0
            if self._auto_ref is None:
                self._auto_ref = StationKeeping(d.mode_entry_eta)
            ref = self._auto_ref.sample(t - self._auto_t0)
        if d.mode_changed and hasattr(self.controller, "on_mode_change"):
            self.controller.on_mode_change()
        return d, ref
