"""Every Zenoh key expression of the stack, in one place, and the key of each payload type.

Concrete keys are for publishing; the ``*_ALL`` wildcards are for listening. ``vehicle`` is the
vehicle id (one path segment: letters, digits, ``_`` and ``-``). :data:`PAYLOAD_KEYS` is the one
table of which payload goes on which key: publishers and the mailbox's channels take it from
:func:`key_for`.
"""

from __future__ import annotations

import re
from typing import Callable

from rov_hil.contract.messages import (
    ArmJoints,
    ControlEvent,
    ControlStatus,
    DepthSample,
    Estimate,
    GcsHeartbeat,
    ImuSample,
    LeakStatus,
    OperatorInput,
    OperatorRequest,
    ParamSet,
    ParamValue,
    Payload,
    RequestResult,
    Setpoint,
    SimClock,
    SimTruth,
    ThrusterCommand,
    ThrusterStatus,
)

ROOT = "rov"
_ID = re.compile(r"^[A-Za-z0-9_\-]+$")


def _v(vehicle: str) -> str:
    if not _ID.match(vehicle):
        raise ValueError(f"vehicle id {vehicle!r} must be one key segment of [A-Za-z0-9_-]")
    return f"{ROOT}/{vehicle}"


def sensor_arm(vehicle: str) -> str:
    """Passive-arm joint angles (:class:`~rov_hil.contract.messages.ArmJoints`)."""
    return f"{_v(vehicle)}/sensor/arm"


def sensor_imu(vehicle: str) -> str:
    """IMU rate and specific force (:class:`~rov_hil.contract.messages.ImuSample`)."""
    return f"{_v(vehicle)}/sensor/imu"


def sensor_depth(vehicle: str) -> str:
    """Depth from the pressure sensor (:class:`~rov_hil.contract.messages.DepthSample`)."""
    return f"{_v(vehicle)}/sensor/depth"


def sensor_leak(vehicle: str) -> str:
    """The hull's leak detector (:class:`~rov_hil.contract.messages.LeakStatus`)."""
    return f"{_v(vehicle)}/sensor/leak"


def thrusters_cmd(vehicle: str) -> str:
    """The eight thruster commands (:class:`~rov_hil.contract.messages.ThrusterCommand`)."""
    return f"{_v(vehicle)}/actuator/thrusters/cmd"


def thrusters_status(vehicle: str) -> str:
    """ESC feedback and health (:class:`~rov_hil.contract.messages.ThrusterStatus`)."""
    return f"{_v(vehicle)}/actuator/thrusters/status"


def state_estimate(vehicle: str) -> str:
    """The estimator's output (:class:`~rov_hil.contract.messages.Estimate`)."""
    return f"{_v(vehicle)}/state/estimate"


def control_status(vehicle: str) -> str:
    """Mode, adaptation and loop timing (:class:`~rov_hil.contract.messages.ControlStatus`)."""
    return f"{_v(vehicle)}/control/status"


def operator_input(vehicle: str) -> str:
    """Pilot stick input (:class:`~rov_hil.contract.messages.OperatorInput`)."""
    return f"{_v(vehicle)}/operator/input"


def operator_request(vehicle: str) -> str:
    """Arm / disarm / mode requests (:class:`~rov_hil.contract.messages.OperatorRequest`)."""
    return f"{_v(vehicle)}/operator/request"


def setpoint(vehicle: str) -> str:
    """External pose setpoint for GUIDED (:class:`~rov_hil.contract.messages.Setpoint`)."""
    return f"{_v(vehicle)}/setpoint"


def operator_heartbeat(vehicle: str) -> str:
    """An allow-listed GCS heartbeat reached the link (:class:`~rov_hil.contract.messages.GcsHeartbeat`)."""
    return f"{_v(vehicle)}/operator/heartbeat"


def operator_result(vehicle: str) -> str:
    """Verdicts on operator requests (:class:`~rov_hil.contract.messages.RequestResult`)."""
    return f"{_v(vehicle)}/operator/result"


def operator_param_set(vehicle: str) -> str:
    """Parameter set requests from the link (:class:`~rov_hil.contract.messages.ParamSet`)."""
    return f"{_v(vehicle)}/operator/param_set"


def control_event(vehicle: str) -> str:
    """Events of the control node (:class:`~rov_hil.contract.messages.ControlEvent`)."""
    return f"{_v(vehicle)}/control/event"


def control_param(vehicle: str) -> str:
    """Answers to parameter sets (:class:`~rov_hil.contract.messages.ParamValue`)."""
    return f"{_v(vehicle)}/control/param"


def control_parameters(vehicle: str) -> str:
    """Queryable of the control node: its whole parameter table, concatenated ``ParamValue`` payloads."""
    return f"{_v(vehicle)}/control/parameters"


def sim_clock(vehicle: str) -> str:
    """Lockstep clock ticks published by the simulator (:class:`~rov_hil.contract.messages.SimClock`)."""
    return f"{_v(vehicle)}/sim/clock"


def sim_truth(vehicle: str) -> str:
    """Simulator ground truth, for tests and logs only (:class:`~rov_hil.contract.messages.SimTruth`)."""
    return f"{_v(vehicle)}/sim/truth"


def alive(vehicle: str, node: str) -> str:
    """Liveliness token of one node."""
    if not _ID.match(node):
        raise ValueError(f"node name {node!r} must be one key segment of [A-Za-z0-9_-]")
    return f"{_v(vehicle)}/alive/{node}"


def alive_all(vehicle: str) -> str:
    """Wildcard over the liveliness tokens of one vehicle."""
    return f"{_v(vehicle)}/alive/*"


def vehicle_all(vehicle: str) -> str:
    """Wildcard over every key of one vehicle (recorders, bridges)."""
    return f"{_v(vehicle)}/**"


#: The key each payload type is published on.
PAYLOAD_KEYS: dict[type[Payload], Callable[[str], str]] = {
    ArmJoints: sensor_arm,
    ImuSample: sensor_imu,
    DepthSample: sensor_depth,
    LeakStatus: sensor_leak,
    ThrusterCommand: thrusters_cmd,
    ThrusterStatus: thrusters_status,
    Estimate: state_estimate,
    ControlStatus: control_status,
    OperatorInput: operator_input,
    OperatorRequest: operator_request,
    Setpoint: setpoint,
    GcsHeartbeat: operator_heartbeat,
    RequestResult: operator_result,
    ParamSet: operator_param_set,
    ControlEvent: control_event,
    ParamValue: control_param,
    SimClock: sim_clock,
    SimTruth: sim_truth,
}


def key_for(payload_type: type[Payload], vehicle: str) -> str:
    """The concrete key a payload type is published on for ``vehicle``."""
    try:
        return PAYLOAD_KEYS[payload_type](vehicle)
    except KeyError:
        raise TypeError(f"no key for payload type {payload_type.__name__}") from None


#: Who may publish what on one vehicle: node name → the payload types it puts. The vehicle hub's
#: access-control list (:mod:`rov_hil.runtime.zenoh_access`) is made from this table, default deny:
#: thruster commands only from the control node, sensors and ESC status only from the driver node,
#: operator keys and the GCS heartbeat only from the operator-link node.
NODE_PUBLISHES: dict[str, tuple[type[Payload], ...]] = {
    "control": (ThrusterCommand, Estimate, ControlStatus, RequestResult, ControlEvent, ParamValue),
    "driver": (ArmJoints, ImuSample, DepthSample, ThrusterStatus),
    "link": (OperatorInput, OperatorRequest, Setpoint, GcsHeartbeat, ParamSet),
}
#: What loop tests add: the simulated vehicle stands where the hardware is, and the lockstep clock
#: (``sim/*``) is published by the simulator or, on a simulated bus, by the driver node. The
#: simulator also plays the scripted operator of the lockstep loop test (a GCS heartbeat, centred
#: sticks, arm and POSHOLD: :mod:`firmware_sim.operator_script`) on the link's keys; on a vehicle
#: only the link node may put those.
LOOP_TEST_PUBLISHES: dict[str, tuple[type[Payload], ...]] = {
    "driver": (SimClock,),
    "firmware_sim": (ArmJoints, ImuSample, DepthSample, LeakStatus, ThrusterStatus, SimTruth, SimClock,
                     OperatorRequest, OperatorInput, GcsHeartbeat),
}
#: Node name → the queryables it declares (the control node's parameter table) and the keys it queries.
NODE_QUERYABLES: dict[str, tuple[Callable[[str], str], ...]] = {"control": (control_parameters,)}
NODE_QUERIES: dict[str, tuple[Callable[[str], str], ...]] = {"link": (control_parameters,)}
