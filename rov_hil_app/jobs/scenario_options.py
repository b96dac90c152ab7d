"""What a run of one of the paper's scenarios is, whichever way it runs: in one process
(``rov-hil sim``) or as a loop test over Zenoh (``rov-hil sil``); each adds its own options."""

from __future__ import annotations

from dataclasses import dataclass

from rov_hil.config import DEFAULT_VEHICLE


@dataclass
class ScenarioOptions:
    """The scenario, the controller and the simulated world of a run (the flags ``sim`` and ``sil`` share)."""

    scenario: str = "point-to-point"
    reference: str = "shaped"  # the scenario's reference form: shaped or paper (docs/control.md)
    controller: str = "asmc"
    vehicle: str = DEFAULT_VEHICLE  # a packaged vehicle name or a TOML path
    duration: float | None = None  # [s]; None = the scenario's default
    seed: int = 0
    adaptation_sign: str = "corrected"  # eq. 21 as corrected, or "paper" as printed
    estimator: str = "ekf"  # the Kalman filter on the simulated sensors; "truth" for the ideal state
    conditions: str = "paper"  # config/sim/<name>.toml
    disturbance: bool = True
    rate_hz: float | None = None  # [Hz]; None = the vehicle's control.rate_hz
    faults: tuple = ()  # firmware_sim.faults.Fault objects (or [[sim.fault]] tables): the simulator's faults

    def resolved_duration(self) -> float:
        from rov_hil.control.reference import DEFAULT_DURATION  # noqa: PLC0415 — light for the launchers

        return float(self.duration if self.duration is not None else DEFAULT_DURATION[self.scenario])

    def header(self, vehicle_name: str) -> dict:
        """The first entries of the run's ``summary.json``: what ran (the vehicle by its name)."""
        return {"scenario": self.scenario, "reference": self.reference, "controller": self.controller,
                "vehicle": vehicle_name, "seed": self.seed, "adaptation_sign": self.adaptation_sign,
                "estimator": self.estimator, "conditions": self.conditions, "disturbance": self.disturbance}
