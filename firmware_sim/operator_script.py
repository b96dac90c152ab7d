"""A scripted operator for loop tests: what the operator-link node would hand the control node.

In the lockstep loop test there is no ground station, so the control node's mode machine and its
failsafes (FS_GCS, FS_PILOT, FS_LEAK) would never run. :class:`OperatorScript` plays a ground
station that is connected and idle: a GCS heartbeat at the GCS's rate (1 Hz, as QGroundControl and
MAVProxy send it), centred sticks at the rate MAVProxy repeats its RC overrides (10 Hz), and, once
at the start, the requests arm then POSHOLD. It produces the same payloads the link node publishes
(``operator/heartbeat``, ``operator/input``, ``operator/request``), on the simulator's tick times,
so a lockstep run stays deterministic (no wall clock anywhere).

The fault schedule cuts it (:meth:`firmware_sim.faults.FaultSchedule.operator_silent`): a lost GCS
link stops heartbeats and sticks, a lost pilot input only the sticks. It exists only in loop tests:
the simulated vehicle publishes it, and only the loop test's access list lets it
(:data:`rov_hil.contract.keys.LOOP_TEST_PUBLISHES`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rov_hil.contract.messages import GcsHeartbeat, OperatorInput, OperatorRequest, Payload

#: what the scripted operator publishes (the link node's keys)
PUBLISHED = (OperatorRequest, OperatorInput, GcsHeartbeat)
_NS = 1e-9  # [s] tick times are whole nanoseconds: 0.3 s due at 0.30000000000000004 s


@dataclass(frozen=True)
class OperatorScriptSettings:
    """Rates and requests of the scripted operator."""

    heartbeat_period_s: float = 1.0  # [s] a GCS's HEARTBEAT
    input_period_s: float = 0.1  # [s] stick input (MAVProxy repeats RC overrides at 10 Hz)
    requests_t_s: float = 0.1  # [s] when the arm and POSHOLD requests go, in that order (the estimate is
    #                            unhealthy over its first ticks: an arm at t = 0 is refused)
    mode: int = 16  # ArduSub POSHOLD
    source: int = 255  # MAVLink system id of the GCS (the default allow-list)

    def __post_init__(self):
        for name in ("heartbeat_period_s", "input_period_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"operator script {name} {getattr(self, name)!r} must be > 0 s")


class OperatorScript:
    """The scripted operator (module docstring); :meth:`payloads` once per simulator tick.

    Parameters
    ----------
    settings : OperatorScriptSettings
    faults : FaultSchedule, optional
        The run's faults; those acting on ``"operator"`` cut heartbeats and sticks.
    """

    def __init__(self, settings: OperatorScriptSettings | None = None, faults=None):
        self.settings = settings or OperatorScriptSettings()
        self.faults = faults
        self._next_hb = 0.0
        self._next_input = 0.0
        self._requested = False
        self.sent = {tp.__name__: 0 for tp in PUBLISHED}

    def payloads(self, t: float) -> list[Payload]:
        """What the operator link hands over by tick time ``t`` [s]: requests first, then sticks and
        the heartbeat (the link node's order: a request is decided before the sticks that follow it)."""
        s = self.settings
        cut_hb, cut_sticks = (self.faults.operator_silent(t) if self.faults is not None and self.faults.on("operator")
                              else (False, False))
        out: list[Payload] = []
        if not self._requested and t >= s.requests_t_s - _NS:
            self._requested = True
            out += [OperatorRequest(t_sample=t, kind=OperatorRequest.ARM, source=s.source),
                    OperatorRequest(t_sample=t, kind=OperatorRequest.SET_MODE, mode=s.mode, source=s.source)]
        if t >= self._next_input - _NS:
            self._next_input = _next_due(self._next_input, s.input_period_s, t)
            if not cut_sticks:
                out.append(OperatorInput(t_sample=t, axes=np.zeros(4), source=s.source))
        if t >= self._next_hb - _NS:
            self._next_hb = _next_due(self._next_hb, s.heartbeat_period_s, t)
            if not cut_hb:
                out.append(GcsHeartbeat(t_sample=t, source=s.source))
        for p in out:
            self.sent[type(p).__name__] += 1
        return out


def _next_due(due: float, period: float, t: float) -> float:
    """The first time on the grid ``due + k·period`` after ``t`` (a late tick skips, never bunches)."""
    while due <= t + _NS:
        due += period
    return due
