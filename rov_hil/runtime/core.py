"""The control core: estimate → (mode logic) → control → allocate → thruster commands, one tick.

It knows nothing about hardware or transport: the loop hands it an :class:`~rov_hil.runtime.inputs.Inputs`
and gets a :class:`~rov_hil.runtime.inputs.TickOutput` (ros2_control's ``update``). Safety policy
lives here, in one place:

* disarmed → every output neutral;
* estimate not healthy (stale or diverged) → outputs neutral, event raised, never acting on old data;
* a non-finite or failed controller output → outputs neutral, counted (no thrust spike);
* a thruster reported unhealthy → its column leaves the allocation and the rest re-solve.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from rov_hil.allocation.allocator import Allocator
from rov_hil.allocation.effectiveness import effectiveness_matrix
from rov_hil.config import VehicleConfig
from rov_hil.contract.messages import ControlStatus, Estimate, ThrusterCommand
from rov_hil.errors import ConfigError
from rov_hil.runtime.inputs import Inputs, TickOutput

HEALTH_OK, HEALTH_STALE, HEALTH_BAD = 0, 1, 2


@dataclass
class EstimateState:
    """η̂, ν̂ and health as the controller sees them."""

    eta: np.ndarray
    nu: np.ndarray
    sigma_eta: np.ndarray = field(default_factory=lambda: np.zeros(6))
    health: int = HEALTH_OK
    sensor_flags: int = 0


class TruthPassthrough:
    """Estimator stand-in for simulation: the true state from ``Inputs.truth``.

    Stale (health 1) when no truth arrived for ``timeout`` seconds.
    """

    name = "truth"

    def __init__(self, timeout: float = 0.05):
        self.timeout = timeout
        self._last = None

    def reset(self, eta0=None, nu0=None) -> None:
        self._last = None

    def step(self, t, arm=(), imu=(), depth=(), truth=None) -> EstimateState:
        if truth is not None:
            self._last = truth
        if self._last is None:
            return EstimateState(np.zeros(6), np.zeros(6), np.full(6, np.inf), HEALTH_BAD, 0b111)
        age = t - self._last.t_sample
        health = HEALTH_OK if age <= self.timeout else HEALTH_STALE
        return EstimateState(self._last.eta.copy(), self._last.nu.copy(), np.zeros(6), health, 0 if health == 0 else 0b1)


@dataclass
class CoreCounters:
    """Things the core refused to act on, by reason."""

    controller_faults: int = 0
    unhealthy_ticks: int = 0
    reallocations: int = 0
    dropped_inputs: dict = field(default_factory=dict)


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

    def __init__(self, vehicle: VehicleConfig, controller, reference, estimator):
        self.vehicle = vehicle
        self.controller = controller
        self.reference = reference
        self.estimator = estimator
        th = vehicle.thrusters
        self.thrust_map = th.thrust_map
        self.B = effectiveness_matrix(th.positions, th.axes)
        self.allocator = Allocator(self.B, th.f_min, th.f_max, vehicle.allocation_weights, vehicle.priority_groups)
        self.armed = False
        self.mode = 3  # ArduSub AUTO: follow the scenario reference
        self.counters = CoreCounters()
        self._saturated = False
        self._seq = 0
        self._n = th.count
        self.last = None  # the last tick's details for recorders: dict

    def arm(self) -> None:
        self.armed = True

    def disarm(self) -> None:
        self.armed = False

    def _update_health(self, inputs: Inputs, events: list) -> None:
        st = inputs.thruster_status
        if st is None:
            return
        mask = np.array([(st.healthy_mask >> i) & 1 for i in range(self._n)], dtype=bool)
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
        ref = self.reference.sample(t)
        n = self._n
        u = np.zeros(n)
        tau_v = np.zeros(6)
        unalloc = np.zeros(6)
        s = np.zeros(6)
        rho = getattr(self.controller, "rho", None)
        active = self.armed
        if active and est.health != HEALTH_OK:
            self.counters.unhealthy_ticks += 1
            active = False
            events.append("estimate not healthy: thrusters neutral")
        if active:
            try:
                out = self.controller.update(t, dt, est.eta, est.nu, ref, saturated=self._saturated)
                if not np.all(np.isfinite(out.tau_v)):
                    raise FloatingPointError(f"non-finite wrench {out.tau_v}")
                alloc = self.allocator.allocate(out.tau_v)
                u, tau_v, unalloc, s, rho = alloc.u, out.tau_v, alloc.unallocated, out.s, out.rho
                self._saturated = alloc.saturated
            except (ArithmeticError, ValueError) as exc:  # singular attitude, non-finite numbers
                self.counters.controller_faults += 1
                events.append(f"controller fault ({exc}): thrusters neutral")
                u = np.zeros(n)
        normalized = self.thrust_map.force_to_normalized(u) if active else np.zeros(n)
        self._seq += 1
        cmd = ThrusterCommand(seq=self._seq, t_sample=t, t_publish=t, armed=int(active), normalized=normalized, force=u)
        estimate = Estimate(seq=self._seq, t_sample=t, t_publish=t, eta=est.eta, nu=est.nu,
                            sigma_eta=np.where(np.isfinite(est.sigma_eta), est.sigma_eta, 1e9),
                            health=est.health, sensor_flags=est.sensor_flags)
        rho_arr = np.zeros(3) if rho is None else np.asarray(rho)
        status = ControlStatus(seq=self._seq, t_sample=t, t_publish=t, mode=self.mode, armed=int(self.armed),
                               rho=rho_arr, s_norm=float(np.linalg.norm(s)), tau=tau_v, unallocated=unalloc,
                               ticks=self._seq)
        self.last = {"est": est, "saturated": self._saturated and active, "rho": rho, "s": s}
        return TickOutput(command=cmd, estimate=estimate, status=status, reference=ref, events=events)
