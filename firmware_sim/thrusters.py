"""Simulated thrusters: command → static map (dead band, asymmetric limits) → first-order lag.

The truth map may differ from the controller's (``efficiency`` per thruster, faults); the lag is
integrated exactly over a step: f ← f + (f_static − f)(1 − e^(−h/T)).
"""

from __future__ import annotations

import math

import numpy as np

from rov_hil.allocation.thruster_map import ThrusterMap, clip_unit
from rov_hil.jit import kernels


def _load_kernels():
    """The compiled kernels of this module (:mod:`firmware_sim.thruster_kernels`), imported when first built (numba)."""
    from firmware_sim import thruster_kernels  # noqa: PLC0415

    return thruster_kernels


class ThrusterBank:
    """The n thrusters of the truth plant.

    Parameters
    ----------
    thrust_map : ThrusterMap
        Static normalized-command → thrust map of the real hardware.
    time_constant : float
        First-order lag T [s]; 0 = instantaneous.
    n : int
        Number of thrusters.
    """

    def __init__(self, thrust_map: ThrusterMap, time_constant: float, n: int = 8):
        self.map = thrust_map
        self.time_constant = float(time_constant)
        self.n = n
        self.efficiency = np.ones(n)  # 0 = dead, 0.5 = half thrust (a test's direct setting)
        self.fault_factor = np.ones(n)  # the thrust factors of the run's faults (firmware_sim.faults)
        self.force = np.zeros(n)  # [N] thrust currently produced
        self.command = np.zeros(n)  # [-] normalized command being applied
        self._static_key: tuple | None = None  # what the kept static force was computed from
        self._static = np.zeros(n)
        self._kernels = kernels(_load_kernels)  # the compiled steps, or None
        self._table = (np.ascontiguousarray(thrust_map.pwm, dtype=float),
                       np.ascontiguousarray(thrust_map.force, dtype=float))
        if self._kernels is not None:  # numba loads a kernel on its first call: here, not on a tick
            self._kernels.sanitize(np.zeros(n))
            self._kernels.lag_step(np.zeros(n), np.ones(n), np.ones(n), np.zeros(n), 0.5, *self._table)

    def set_command(self, normalized) -> None:
        """Apply a normalized command (−1..1); non-finite entries are treated as neutral."""
        c = np.asarray(normalized, dtype=float)
        if self._kernels is not None and c.ndim == 1:  # thruster_kernels.sanitize, the same compiled
            self.command = self._kernels.sanitize(np.ascontiguousarray(c))
            return
        self.command = np.where(np.isfinite(c), clip_unit(c), 0.0)

    def static_force(self) -> np.ndarray:
        """Steady-state thrust for the current command [N].

        Kept while the command, the efficiencies and the fault factors are unchanged (compared by
        value: the plant's substeps of one command share it), so the map runs once per command.
        """
        key = (self.command.tobytes(), self.efficiency.tobytes(), self.fault_factor.tobytes())
        if key != self._static_key:
            self._static = self.map.normalized_to_force(self.command) * self.efficiency * self.fault_factor
            self._static_key = key
        return self._static.copy()

    def advance(self, h: float) -> np.ndarray:
        """Advance the lag by h seconds; returns the thrust at the end of the step [N]."""
        if self._kernels is not None:  # thruster_kernels.lag_step: the map and the lag compiled
            k = 1.0 if self.time_constant <= 0.0 else 1.0 - math.exp(-h / self.time_constant)
            self.force = self._kernels.lag_step(self.command, np.asarray(self.efficiency, dtype=float),
                                                np.asarray(self.fault_factor, dtype=float),
                                                np.asarray(self.force, dtype=float), k, *self._table)
            return self.force
        target = self.static_force()
        if self.time_constant <= 0.0:
            self.force = target
        else:  # f + (f_static − f)(1 − e^(−h/T)) on floats (eight values: numpy's per-call cost dominates)
            k = 1.0 - math.exp(-h / self.time_constant)
            self.force = np.array([f + (t - f) * k for f, t in zip(self.force.tolist(), target.tolist())])
        return self.force
