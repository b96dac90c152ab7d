"""The control core, assembled in one place from one spec, for every job.

``rov-hil sim`` and ``compare``, the lockstep bus loop test, the control node (``rov-hil run``) and
the in-process real-time run with a ground station all build their :class:`~rov_hil.runtime.core.ControlCore`
here from a :class:`CoreSpec`: the controller and its adaptation sign, the scenario, the estimator,
the operator config (a mode machine: arming, modes, failsafes) and the clock it will tick on.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rov_hil.errors import ConfigError

_SIGNS = {"corrected": +1, "paper": -1, +1: +1, -1: -1}


@dataclass(frozen=True)
class CoreSpec:
    """What a control core is made of.

    Attributes
    ----------
    controller : str
        ``asmc``, ``smc`` or ``pid`` (:func:`rov_hil.control.factory.make_controller`).
    adaptation_sign : str or int
        eq. 21 as ``corrected`` (+1) or as printed in the ``paper`` (−1).
    scenario : str
        The reference without an operator; with one, what AUTO follows from where the vehicle is
        at mode entry.
    reference : str
        The scenario's reference form, ``shaped`` or ``paper`` (:mod:`rov_hil.control.reference`).
    estimator : str
        ``ekf``, ``ukf`` or ``truth`` (the simulator's ground truth; simulation only).
    operator : str
        Operator config (``config/operator/<name>.toml`` or a path): the core runs its mode
        machine. ``""``: no mode machine, the core follows the scenario and arms on ``arm()``.
    truth_stale_s : float, optional
        [s] the truth estimator is degraded after this long without ``sim/truth`` (default its
        own); bad after the vehicle's IMU bad timeout.
    wall : bool
        The core will tick on a wall clock, whose first tick is not at t = 0: the scenario starts
        at the first tick and a filter starts at its first sample.
    """

    controller: str = "asmc"
    adaptation_sign: str | int = "corrected"
    scenario: str = "point-to-point"
    reference: str = "shaped"
    estimator: str = "ekf"
    operator: str = ""
    truth_stale_s: float | None = None
    wall: bool = False


class FromFirstTick:
    """A reference whose time starts at the first tick it is sampled at (wall-clock runs)."""

    def __init__(self, reference):
        self.reference = reference
        self.name = getattr(reference, "name", "reference")
        self.t0: float | None = None

    def sample(self, t: float):
        if self.t0 is None:
            self.t0 = float(t)
        return self.reference.sample(t - self.t0)


class _AutoTrajectory:
    """What AUTO follows: the scenario, from where the vehicle is at mode entry."""

    def __init__(self, scenario: str, form: str = "shaped"):
        self.scenario = scenario
        self.form = form

    def __call__(self, start):
        from rov_hil.control.reference import make_reference  # noqa: PLC0415

        return make_reference(self.scenario, start=start, form=self.form)


def check_vehicle(vehicle) -> None:
    """Read every table of the vehicle file once, so that a wrong key or value anywhere fails now.

    ``load_vehicle`` checks the tables the model needs; the gains of every controller (not only the
    one chosen), the sensors, the estimator and the arm are read by the modules that own them.

    Raises
    ------
    ConfigError
        Naming the file, the dotted field and the offending value (or the unknown key).
    """
    from rov_hil.allocation.isolation import IsolationSettings  # noqa: PLC0415
    from rov_hil.arm import ArmGeometry  # noqa: PLC0415
    from rov_hil.control.gains import ASMCGains, PIDGains, SMCGains  # noqa: PLC0415
    from rov_hil.estimation.specs import SensorSpecs  # noqa: PLC0415
    from rov_hil.estimation.tuning import EstimatorTuning  # noqa: PLC0415

    control = vehicle.section("control")
    for key, gains in (("asmc", ASMCGains), ("smc", SMCGains), ("pid", PIDGains)):
        if control.has(key):
            gains.from_section(control.section(key))
    IsolationSettings.from_section(control.section("isolation", required=False))
    SensorSpecs.from_config(vehicle)
    EstimatorTuning.from_config(vehicle)
    ArmGeometry.from_config(vehicle)


def build_core(spec: CoreSpec, vehicle, eta0=None, reference_start=None):
    """The :class:`~rov_hil.runtime.core.ControlCore` of ``spec`` for ``vehicle``, starting at ``eta0``.

    The estimator starts at ``eta0`` (where the vehicle is); the scenario's reference starts at
    ``reference_start`` (default ``eta0``): a sweep starts the vehicle off its reference's start.

    Raises
    ------
    ConfigError
        An unknown controller, adaptation sign, scenario, reference form or estimator, or a bad
        operator config.
    """
    from rov_hil.control.factory import make_controller  # noqa: PLC0415
    from rov_hil.control.reference import REFERENCE_FORMS, make_reference  # noqa: PLC0415
    from rov_hil.estimation import make_estimator  # noqa: PLC0415
    from rov_hil.estimation.truth import TruthEstimator  # noqa: PLC0415
    from rov_hil.runtime.core import ControlCore  # noqa: PLC0415

    if spec.adaptation_sign not in _SIGNS:
        raise ConfigError(f"adaptation sign {spec.adaptation_sign!r}: 'corrected' or 'paper'")
    if spec.reference not in REFERENCE_FORMS:
        raise ConfigError(f"reference form {spec.reference!r}: one of {', '.join(REFERENCE_FORMS)}")
    check_vehicle(vehicle)
    eta0 = np.zeros(6) if eta0 is None else np.asarray(eta0, dtype=float)
    controller = make_controller(spec.controller, vehicle, adaptation_sign=_SIGNS[spec.adaptation_sign])
    reference = make_reference(spec.scenario, start=eta0 if reference_start is None else reference_start,
                               form=spec.reference)
    modes = trajectory = None
    if spec.operator:
        from rov_hil.supervisor import ModeMachine, load_operator_config  # noqa: PLC0415

        modes = ModeMachine.from_config(load_operator_config(spec.operator))
        trajectory = _AutoTrajectory(spec.scenario, spec.reference)
    elif spec.wall:
        reference = FromFirstTick(reference)
    if spec.estimator == "truth":
        estimator = TruthEstimator.from_config(vehicle, stale_s=spec.truth_stale_s)
    else:
        try:
            estimator = make_estimator(vehicle, kind=spec.estimator)
        except ValueError as exc:
            raise ConfigError(f"estimator {spec.estimator!r}: {exc}") from exc
    if hasattr(estimator, "reset"):
        # lockstep starts at t = 0; a wall-clock run at its first sample
        estimator.reset(eta0, np.zeros(6), None if spec.wall else 0.0)
    return ControlCore(vehicle, controller, reference, estimator, modes=modes, trajectory_factory=trajectory)
