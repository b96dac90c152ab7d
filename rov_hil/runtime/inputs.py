"""What the loop hands the control core each tick, and what it gets back.

The hardware side (in-process simulator, Zenoh mailboxes, drivers) collects everything that arrived
since the previous tick into an :class:`Inputs`; the core answers with a :class:`TickOutput`. Both
are plain data: the core never touches I/O.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

from rov_hil.contract.messages import (
    ArmJoints,
    ControlStatus,
    DepthSample,
    Estimate,
    ImuSample,
    LeakStatus,
    OperatorInput,
    OperatorRequest,
    ParamSet,
    Setpoint,
    SimTruth,
    ThrusterCommand,
    ThrusterStatus,
)


@dataclass
class Inputs:
    """Everything new since the previous tick, oldest first within each list.

    ``truth`` is set only by simulators (tests, ``--estimator truth``); the vehicle never has it.
    ``dropped`` counts payloads the hardware side rejected (malformed, stale, out of order) since
    the previous tick, by reason.
    """

    arm: list[ArmJoints] = field(default_factory=list)
    imu: list[ImuSample] = field(default_factory=list)
    depth: list[DepthSample] = field(default_factory=list)
    leak: list[LeakStatus] = field(default_factory=list)  # the leak detector's readings (the supervisor's)
    thruster_status: ThrusterStatus | None = None
    operator_input: list[OperatorInput] = field(default_factory=list)
    operator_requests: list[OperatorRequest] = field(default_factory=list)
    setpoint: Setpoint | None = None
    param_sets: list[ParamSet] = field(default_factory=list)  # parameter set requests (the node answers them)
    truth: SimTruth | None = None
    dropped: dict[str, int] = field(default_factory=dict)
    gcs_heartbeat_t: float | None = None  # [s] last heartbeat of an allow-listed GCS (operator link), loop time
    overrun_streak: int = 0  # [-] consecutive late ticks of the loop so far


@dataclass
class TickOutput:
    """What the core decided this tick."""

    command: ThrusterCommand
    estimate: Estimate
    status: ControlStatus
    reference: object = None  # rov_hil.control.reference.ReferenceSample for recorders
    events: list[str] = field(default_factory=list)  # human-readable events (mode changes, failsafes)
    decision: object = None  # rov_hil.supervisor.ModeDecision when a mode machine runs
    request_results: tuple = ()  # verdicts on this tick's operator requests (for COMMAND_ACK)
    saturated: bool = False  # the allocator could not produce the demanded wrench (thrusters active)


#: The Inputs field each payload type goes into (lists append, single fields keep the newest).
INPUT_FIELDS: dict[type, str] = {
    ArmJoints: "arm", ImuSample: "imu", DepthSample: "depth", LeakStatus: "leak", ThrusterStatus: "thruster_status",
    OperatorInput: "operator_input", OperatorRequest: "operator_requests", Setpoint: "setpoint",
    ParamSet: "param_sets", SimTruth: "truth",
}
#: the Inputs fields that collect every sample (the others keep the newest)
LIST_FIELDS = frozenset(f.name for f in fields(Inputs) if f.default_factory is list)


def add_payloads(inputs: Inputs, payloads) -> Inputs:
    """Sort ``payloads`` (oldest first) into ``inputs`` by type; returns ``inputs``.

    Raises
    ------
    TypeError
        For a payload type the loop has no field for (a bug of the caller, not bad input).
    """
    for p in payloads:
        name = INPUT_FIELDS.get(type(p))
        if name is None:
            raise TypeError(f"no Inputs field for {type(p).__name__}")
        if name in LIST_FIELDS:
            getattr(inputs, name).append(p)
        else:
            setattr(inputs, name, p)
    return inputs
