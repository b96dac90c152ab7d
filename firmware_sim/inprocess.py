"""The simulated vehicle as an in-process hardware component (ros2_control's mock system).

It has the same shape as every hardware backend of the loop — ``configure / activate / read(t, dt) /
write(t, dt, command) / deactivate / shutdown`` — so the control core cannot tell it from the real
vehicle. ``write`` applies the thruster command for [t, t + dt) and advances the truth plant by
``substeps`` RK4 steps; ``read`` returns what the sensors delivered since the previous read and,
for tests and logs, the ground truth.

The hull's leak detector (``[sensors.leak]`` of the vehicle) is part of the vehicle, not of the
sensor suite: it reports dry at its rate with or without the other sensors, and wet after
:meth:`InProcessVehicle.set_leak`.
"""

from __future__ import annotations

import math

import numpy as np

from firmware_sim.faults import FaultSchedule, as_faults
from firmware_sim.plant import TruthPlant
from firmware_sim.sensors import LeakDetectorSim
from firmware_sim.thrusters import ThrusterBank
from firmware_sim.truth import SimConditions, make_disturbance, truth_params
from rov_hil.allocation.effectiveness import effectiveness_matrix
from rov_hil.config import VehicleConfig
from rov_hil.contract.messages import SimTruth, ThrusterCommand, ThrusterStatus
from rov_hil.estimation.specs import SensorSpecs
from rov_hil.jit import kernels
from rov_hil.runtime.inputs import Inputs, add_payloads


def _load_kernels():
    """The compiled substeps (:mod:`firmware_sim.inprocess_kernels`), imported when first built (numba)."""
    from firmware_sim import inprocess_kernels  # noqa: PLC0415

    return inprocess_kernels


class InProcessVehicle:
    """Truth plant + thrusters (+ sensors) of one seeded simulated vehicle.

    Parameters
    ----------
    vehicle : VehicleConfig
        The vehicle (nominal parameters, thruster layout).
    conditions : SimConditions
        Model error and disturbance settings.
    seed : int
        Seeds the truth parameters, the disturbance and the sensor noise.
    eta0 : (6,) array, optional
        Initial pose.
    sensors : object, optional
        A sensor suite with ``sample(t, eta, nu, nu_dot) -> list[payload]``; without one, only the
        truth is delivered (``--estimator truth``).
    faults : FaultSchedule, optional
        The run's faults: the thrusters' and the sample transport's act here, the sensors' in the
        sensor suite (which shares the schedule).
    """

    def __init__(self, vehicle: VehicleConfig, conditions: SimConditions, seed: int = 0, eta0=None, sensors=None,
                 faults: FaultSchedule | None = None):
        self.vehicle = vehicle
        self.conditions = conditions
        rng = np.random.default_rng(seed)
        self.truth_params = truth_params(vehicle.params, conditions, rng)
        self.disturbance = make_disturbance(conditions, rng)
        self.plant = TruthPlant(self.truth_params, self.disturbance, eta0=eta0)
        self.B = effectiveness_matrix(vehicle.thrusters.positions, vehicle.thrusters.axes)
        self.thrusters = ThrusterBank(vehicle.thrusters.thrust_map, conditions.thruster_time_constant, vehicle.thrusters.count)
        self.sensors = sensors
        self.faults = faults if faults is not None else FaultSchedule()
        leak = SensorSpecs.from_config(vehicle).leak
        self.leak = LeakDetectorSim(leak) if leak.enabled else None  # None: the vehicle has no leak detector
        self._pending: list = []
        self._mask_key: tuple | None = None  # (efficiency, reported failures) the kept healthy mask is of
        self._mask = 0
        self._seq = 0
        self.active = False
        k = kernels(_load_kernels)  # a tick's substeps in one compiled call, or None: the loop in advance
        self._substeps = None
        if k is not None and self.plant._kernel is not None and self.thrusters._kernels is not None:
            self._substeps = k.substeps
            n = self.thrusters.n  # numba loads a kernel on its first call: here, not on a tick
            k.substeps(self.plant._kernel[1], np.zeros(12), 0.0, 1e-3, 2, self.B, np.zeros(n), np.ones(n), np.ones(n),
                       np.zeros(n), 0.5, *self.thrusters._table)

    # --- lifecycle (ros2_control-like) ----------------------------------------------------------
    def configure(self) -> None:
        """Nothing to open in-process."""

    def activate(self) -> None:
        self.active = True

    def deactivate(self) -> None:
        self.active = False
        self.thrusters.set_command(np.zeros(self.thrusters.n))

    def shutdown(self) -> None:
        self.deactivate()

    # --- fault injection ------------------------------------------------------------------------
    def set_thruster_efficiency(self, index: int, efficiency: float) -> None:
        """Thruster ``index`` (0-based) produces ``efficiency`` × its thrust (0 = failed)."""
        self.thrusters.efficiency[index] = float(efficiency)

    def set_leak(self, wet: bool, probe: int = 0) -> None:
        """The leak detector's probe ``probe`` reports water (``wet``) from its next sample on.

        Raises
        ------
        RuntimeError
            If the vehicle has no leak detector (``[sensors.leak] enabled = false``).
        """
        if self.leak is None:
            raise RuntimeError(f"{self.vehicle.name}: no leak detector ([sensors.leak] enabled = false)")
        self.leak.set_wet(wet, probe)

    # --- I/O --------------------------------------------------------------------------------
    def truth(self, t: float) -> SimTruth:
        x = self.plant.x.copy()  # η and ν: the two halves of one copy of the state
        return SimTruth(seq=self._seq, t_sample=t, t_publish=t, eta=x[:6], nu=x[6:], thrust=self.thrusters.force.copy())

    def read(self, t: float, dt: float) -> Inputs:
        """Sensor samples since the previous read, thruster status, and the truth at t."""
        inputs = add_payloads(Inputs(truth=self.truth(t)), self.faults.transport(t, self._pending))
        self._pending = []
        failed = self.faults.reported_failed(t)
        efficiency = self.thrusters.efficiency.tolist()
        key = (efficiency, failed)
        if key != self._mask_key:  # the mask changes only with a fault or a test's setting
            self._mask = sum(1 << i for i, e in enumerate(efficiency) if e > 0 and not failed >> i & 1)
            self._mask_key = key
        mask = self._mask
        inputs.thruster_status = ThrusterStatus(seq=self._seq, t_sample=t, t_publish=t, healthy_mask=mask)
        return inputs

    def write(self, t: float, dt: float, command: ThrusterCommand) -> None:
        """Apply the command over [t, t + dt) and advance the plant (and sensors) to t + dt."""
        if self.active and command.armed:
            outputs = command.normalized
        else:
            outputs = np.zeros(self.thrusters.n)  # disarmed means zero thrust
        self._pending.extend(self.advance(t, dt, outputs))

    def advance(self, t: float, dt: float, outputs) -> list:
        """Drive the thrusters with ``outputs`` (−1..1, what the ESCs apply) over [t, t + dt): the
        thruster lag and the plant in ``substeps`` RK4 steps; returns the sensor samples taken on the
        way (one set after each step). The simulated bus devices call it with their ESCs' outputs.
        Where numba imports the substeps run as one compiled call (:meth:`_compiled_substeps`), the
        loop over the thrusters' and the plant's steps below being its oracle and fallback."""
        outputs, self.thrusters.fault_factor = self.faults.thruster_outputs(t, outputs)
        if self.leak is not None and self.faults.on("vehicle"):
            for probe, wet in self.faults.wet_probes(t).items():
                self.leak.set_wet(wet, probe)
        self.thrusters.set_command(outputs)
        n = self.conditions.substeps
        h = dt / n
        samples = []
        rows = self._compiled_substeps(h, n) if self._substeps is not None else None
        for k in range(n):
            if rows is None:
                u = self.thrusters.advance(h)
                self.plant.step(h, self.B @ u)
                x, nu_dot = self.plant.x.tolist(), self.plant.nu_dot.tolist()
            else:
                m = self.thrusters.n
                x, nu_dot = rows[k][m:m + 12], rows[k][m + 12:m + 18]
            tk = t + (k + 1) * h
            if self.sensors is not None:
                samples.extend(self.sensors.sample(tk, x[:6], x[6:], nu_dot))
            if self.leak is not None:
                samples.extend(self.leak.sample(tk))
        self._seq += 1
        return samples

    def _compiled_substeps(self, h: float, n: int) -> list[list[float]]:
        """The ``n`` substeps of :meth:`advance` (thruster lag, τ_v = B u, RK4) in one call of
        :func:`firmware_sim.inprocess_kernels.substeps`; leaves the thrusters and the plant as the
        loop would, and returns the rows [thrust, state, ν̇, τ_v] after each substep as floats."""
        th, plant = self.thrusters, self.plant
        assert self._substeps is not None and plant._kernel is not None
        k = 1.0 if th.time_constant <= 0.0 else 1.0 - math.exp(-h / th.time_constant)
        t = float(plant.t)
        out = self._substeps(plant._kernel[1], np.asarray(plant.x, dtype=float), t, float(h), n, self.B, th.command,
                             np.asarray(th.efficiency, dtype=float), np.asarray(th.fault_factor, dtype=float),
                             np.asarray(th.force, dtype=float), k, *th._table)
        m = th.n
        last = out[n - 1]
        th.force = last[:m].copy()
        plant.x, plant._nu_dot, plant._tau = last[m:m + 12].copy(), last[m + 12:m + 18].copy(), last[m + 18:].copy()
        for _ in range(n):
            t = t + h
        plant.t = t
        return out.tolist()


def create(vehicle: VehicleConfig, *, conditions: str | SimConditions = "paper", seed: int = 0, eta0=None,
           disturbance: bool = True, sensors=None, faults=(), perturbation=None) -> InProcessVehicle:
    """Factory used by the backend registry (``rov_hil_app.hardware``).

    ``sensors="default"`` builds the vehicle's simulated arm encoders, IMU and depth sensor
    (:class:`firmware_sim.sensors.SensorSuite`, seeded by ``seed``); ``None`` delivers truth only.
    ``faults`` are :class:`firmware_sim.faults.Fault` objects (or their ``[[sim.fault]]`` tables), one
    schedule seeded by ``seed`` for the thrusters, the sensors and the sample transport.
    ``perturbation`` (:class:`firmware_sim.variation.Perturbation`, a sweep's draw for this seed)
    widens or narrows the conditions, scales the default sensors' noise and bias levels and adds its
    thruster failures; its start offset is the caller's to add to ``eta0`` (the core starts there too).
    """
    faults = as_faults(faults)
    cond = conditions if isinstance(conditions, SimConditions) else SimConditions.load(conditions)
    if perturbation is not None:
        cond = perturbation.conditions(cond)
        faults = (*faults, *perturbation.faults)
    schedule = FaultSchedule(faults, seed=seed)
    if not disturbance:
        cond = cond.without_disturbance()
    if isinstance(sensors, str):
        if sensors != "default":
            raise ValueError(f"sensors must be None, 'default' or a sensor suite, got {sensors!r}")
        from firmware_sim.sensors import SensorSuite  # noqa: PLC0415

        specs = SensorSpecs.from_config(vehicle)
        if perturbation is not None:
            specs = perturbation.sensor_specs(specs)
        sensors = SensorSuite(vehicle, seed=seed, specs=specs, faults=schedule)
    return InProcessVehicle(vehicle, cond, seed=seed, eta0=eta0, sensors=sensors, faults=schedule)
