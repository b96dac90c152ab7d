"""Checks on a flight log that hold on a busy host too: they separate what the controller did from
what a stalled host made it do."""

import numpy as np


def steady(log, late_s: float = 0.001) -> np.ndarray:
    """Per tick of the log: True where this tick and the one before it started on time (lateness
    below ``late_s``, no overrun between them) with the same estimate health, so a change of the
    command from one to the other is the controller's own, not the response to a host stall or to an
    estimate that went bad or came back."""
    loop = log.topic("/control/loop")
    late = np.array([r["lateness"] for r in loop], dtype=float) < late_s
    overruns = np.array([r["overruns"] for r in loop], dtype=float)
    health = log.column("/state/estimate", "health")
    out = np.zeros(len(loop), dtype=bool)
    out[1:] = late[1:] & late[:-1] & (np.diff(overruns) == 0) & (health[1:] == health[:-1])
    return out
