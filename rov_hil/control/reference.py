"""Reference trajectories η_d(t) with consistent η̇_d(t), η̈_d(t).

Each reference is a pure function of time. Angles are not wrapped inside a reference (ψ_d of the
circle grows without bound); the controller wraps the *error*.

Two forms of the paper's experiments (:data:`REFERENCE_FORMS`):

``shaped`` (the default)
    The point-to-point move is a quintic from the start to the target over 8 s; the circle blends
    from the start pose onto the circle over 8 s. The reference is one the thrusters can follow.
``paper``
    As Hoang & Kreuzer §5 print them: the target from t = 0 (a step from the start), and the
    circle x = R cos ωt, y = R sin ωt from t = 0 with the vehicle at the start pose (the origin).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ReferenceSample:
    """η_d, η̇_d, η̈_d at one time (earth frame, [m, rad], [m/s, rad/s], [m/s², rad/s²])."""

    eta: np.ndarray
    eta_dot: np.ndarray
    eta_ddot: np.ndarray


def quintic_blend(t: float, duration: float) -> tuple[float, float, float]:
    """σ(t) = 10τ³ − 15τ⁴ + 6τ⁵ with τ = t/T, and its first two time derivatives.

    σ rises smoothly from 0 to 1 over [0, T] with zero velocity and acceleration at both ends.
    T ≤ 0 is a step: σ = 1 from t = 0 on (0 before), with no derivatives.
    """
    if duration <= 0:
        return (1.0 if t >= 0 else 0.0), 0.0, 0.0
    tau = min(max(t / duration, 0.0), 1.0)
    if tau >= 1.0:
        return 1.0, 0.0, 0.0
    if tau <= 0.0:
        return 0.0, 0.0, 0.0
    s = tau**3 * (10 - 15 * tau + 6 * tau**2)
    sd = 30 * tau**2 * (1 - tau) ** 2 / duration
    sdd = 60 * tau * (1 - tau) * (1 - 2 * tau) / duration**2
    return s, sd, sdd


class StationKeeping:
    """Hold a fixed pose: η_d = const, η̇_d = η̈_d = 0."""

    name = "station-keeping"

    def __init__(self, eta_hold):
        self.eta_hold = np.asarray(eta_hold, dtype=float).copy()

    def sample(self, t: float) -> ReferenceSample:
        return ReferenceSample(self.eta_hold.copy(), np.zeros(6), np.zeros(6))


class PointToPoint:
    """Quintic move from ``start`` to ``target`` over ``duration`` seconds, then hold (paper §5, exp. 1).

    ``duration`` 0 is the paper's form: a step to the target at ``t0``.
    """

    name = "point-to-point"

    def __init__(self, start, target, duration: float, t0: float = 0.0):
        self.start = np.asarray(start, dtype=float).copy()
        self.target = np.asarray(target, dtype=float).copy()
        self.duration = float(duration)
        self.t0 = float(t0)

    def sample(self, t: float) -> ReferenceSample:
        s, sd, sdd = quintic_blend(t - self.t0, self.duration)
        d = self.target - self.start
        return ReferenceSample(self.start + s * d, sd * d, sdd * d)


class Circle:
    """Circle x = R cos ωt, y = R sin ωt, z = z_c, ψ = π/2 + ωt (paper §5, exp. 2), ω = V/R.

    The vehicle starts at ``start`` (generally off the circle); the reference blends from the
    start pose onto the circle with a quintic σ(t) over ``blend`` seconds,
    η_d = (1 − σ) η_start + σ η_circle, so η̇_d and η̈_d stay continuous and consistent.
    ``blend`` 0 is the paper's form: the pure circle from t = 0, wherever the vehicle starts.
    """

    name = "circle"

    def __init__(self, radius: float = 3.0, speed: float = 0.5, depth: float = 1.0, start=None, blend: float = 8.0):
        self.radius = float(radius)
        self.omega = float(speed) / float(radius)
        self.depth = float(depth)
        self.start = np.zeros(6) if start is None else np.asarray(start, dtype=float).copy()
        self.blend = float(blend)

    def circle(self, t: float) -> ReferenceSample:
        """The pure circle (no blend)."""
        R, w = self.radius, self.omega
        c, s = math.cos(w * t), math.sin(w * t)
        eta = np.array([R * c, R * s, self.depth, 0.0, 0.0, math.pi / 2 + w * t])
        eta_d = np.array([-R * w * s, R * w * c, 0.0, 0.0, 0.0, w])
        eta_dd = np.array([-R * w * w * c, -R * w * w * s, 0.0, 0.0, 0.0, 0.0])
        return ReferenceSample(eta, eta_d, eta_dd)

    def sample(self, t: float) -> ReferenceSample:
        c = self.circle(t)
        s, sd, sdd = quintic_blend(t, self.blend)
        if s >= 1.0:
            return c
        d = c.eta - self.start
        # product rule on (1 − σ) η_start + σ η_circle
        eta = self.start + s * d
        eta_dot = s * c.eta_dot + sd * d
        eta_ddot = s * c.eta_ddot + 2 * sd * c.eta_dot + sdd * d
        return ReferenceSample(eta, eta_dot, eta_ddot)


SCENARIOS = ("point-to-point", "circle", "station-keeping")

#: the forms of the scenarios' references (module docstring): the default first
REFERENCE_FORMS = ("shaped", "paper")

#: [s] the quintic move of point-to-point and the circle's blend in the shaped form
SHAPED_S = 8.0

#: default duration [s] per scenario (≥ 40 s point-to-point, ≥ 60 s circle)
DEFAULT_DURATION = {"point-to-point": 40.0, "circle": 60.0, "station-keeping": 60.0}


def make_reference(scenario: str, start=None, form: str = "shaped", **kw):
    """The paper's scenarios by name, in one of the :data:`REFERENCE_FORMS`.

    Parameters
    ----------
    scenario : {"point-to-point", "circle", "station-keeping"}
    start : (6,) array, optional
        Initial pose of the vehicle (default: the origin).
    form : {"shaped", "paper"}
        ``shaped``: the 8 s quintic move / blend onto the circle; ``paper``: the step to the target
        and the circle from t = 0, as the paper prints them. Station keeping is the same in both.
    """
    if form not in REFERENCE_FORMS:
        raise ValueError(f"unknown reference form {form!r}; choose one of {', '.join(REFERENCE_FORMS)}")
    shaped = SHAPED_S if form == "shaped" else 0.0
    start = np.zeros(6) if start is None else np.asarray(start, dtype=float)
    if scenario == "point-to-point":
        target = np.asarray(kw.get("target", [3.0, 2.5, 2.0, 0.0, 0.0, 1.0]), dtype=float)
        return PointToPoint(start, target, kw.get("move_duration", shaped))
    if scenario == "circle":
        return Circle(kw.get("radius", 3.0), kw.get("speed", 0.5), kw.get("depth", 1.0), start, kw.get("blend", shaped))
    if scenario == "station-keeping":
        return StationKeeping(kw.get("hold", start))
    raise ValueError(f"unknown scenario {scenario!r}; choose one of {', '.join(SCENARIOS)}")
