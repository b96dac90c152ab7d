"""The message and key contract between nodes.

:mod:`rov_hil.contract.keys` holds every Zenoh key expression; :mod:`rov_hil.contract.messages` the
typed, versioned payloads. Drivers and the simulator import only this package (and config/math
helpers) from :mod:`rov_hil`.
"""

from rov_hil.contract import keys
from rov_hil.contract.messages import (
    ArmJoints,
    ControlStatus,
    DepthSample,
    Estimate,
    ImuSample,
    LeakStatus,
    OperatorInput,
    OperatorRequest,
    Payload,
    Setpoint,
    SimClock,
    SimTruth,
    ThrusterCommand,
    ThrusterStatus,
    decode,
    PAYLOAD_TYPES,
)

__all__ = [
    "keys",
    "Payload",
    "ArmJoints",
    "ImuSample",
    "DepthSample",
    "LeakStatus",
    "ThrusterCommand",
    "ThrusterStatus",
    "Estimate",
    "ControlStatus",
    "OperatorInput",
    "OperatorRequest",
    "Setpoint",
    "SimClock",
    "SimTruth",
    "decode",
    "PAYLOAD_TYPES",
]
