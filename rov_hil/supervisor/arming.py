"""Which operator requests are accepted: arming, disarming, mode changes, and the reason for a refusal."""

from __future__ import annotations

import numpy as np

from rov_hil.contract.messages import OperatorRequest
from rov_hil.estimation.health import HEALTH_OK, usable
from rov_hil.supervisor.config import FailsafeSettings, ModeSettings
from rov_hil.supervisor.types import FAILSAFE_BIT, FAILSAFE_ORDER, NEEDS_ESTIMATE, Action, Mode, ModeState

def check_request(settings: ModeSettings, fs: FailsafeSettings, state: ModeState, request: OperatorRequest,
                  estimate_health: int | None = None) -> str | None:
    """Why ``request`` would be refused in ``state``, or None if it would be accepted.

    The same rules :func:`step` applies; the operator link calls this to answer COMMAND_ACK.
    """
    health = state.last_health if estimate_health is None else estimate_health
    if request.source not in settings.allowed_sources:
        return f"source sysid {request.source} is not allowed"
    if request.kind == OperatorRequest.DISARM:
        return None
    if request.kind == OperatorRequest.ARM:
        if state.armed:
            return None
        if health != HEALTH_OK:
            return "estimate unhealthy"
        blocking = [n for n in FAILSAFE_ORDER
                    if state.failsafe_bits & FAILSAFE_BIT[n] and getattr(fs, n).action not in (Action.NONE, Action.WARN)]
        if blocking:
            return f"failsafe active: {', '.join(blocking)}"
        if state.mode not in settings.arming_modes:
            return f"arming not allowed in {state.mode.name}"
        if settings.require_centred_sticks and np.any(state.axes != 0.0):
            return "sticks not centred"
        return None
    if request.kind == OperatorRequest.SET_MODE:
        try:
            mode = Mode(request.mode)
        except ValueError:
            return f"unknown mode {request.mode}"
        if mode in NEEDS_ESTIMATE and not usable(health):
            return f"{mode.name} needs an estimate (it is bad)"
        return None
    return f"unknown request kind {request.kind}"
