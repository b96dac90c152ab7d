"""Setpoint shaping: sticks → setpoint velocity → rate-, acceleration- and jerk-limited setpoint on the held axes.

Pure functions of numpy vectors; :func:`shape_setpoint` moves the setpoint of one tick of the
active mode (the module docstring of :mod:`rov_hil.supervisor` tells the rules).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from rov_hil.kinematics import pose_error, wrap
from rov_hil.supervisor.config import ModeSettings
from rov_hil.supervisor.types import Mode

if TYPE_CHECKING:
    from rov_hil.supervisor.machine import Working

def shape_sticks(axes, deadband: float, gain: float) -> np.ndarray:
    """Dead band with rescale, clip to ±1, then gain: a(|a|>d) = sign(a)(|a|−d)/(1−d)."""
    a = clip(np.asarray(axes, dtype=float), -1.0, 1.0)
    mag = np.maximum(np.abs(a) - deadband, 0.0) / (1.0 - deadband)
    return np.sign(a) * mag * gain


def clip(x, lo, hi):
    # np.minimum/np.maximum: the same as np.clip, several times cheaper on 6-vectors
    return np.minimum(np.maximum(x, lo), hi)


def wrap_pose(p: np.ndarray) -> np.ndarray:
    """Copy of a 6-vector with its angle entries (3..5) wrapped to (−π, π]."""
    out = np.array(p, dtype=float)
    out[3], out[4], out[5] = wrap(out[3]), wrap(out[4]), wrap(out[5])
    return out




def rate_limited_step(p: np.ndarray, v: np.ndarray, a: np.ndarray, v_cmd: np.ndarray, a_max: np.ndarray,
                      j_max: np.ndarray, dt: float):
    """One step of a velocity command through an acceleration and a jerk limit.

    With e = v_cmd − v and J = j_max·dt the largest change of acceleration in one tick, the
    acceleration aimed at is the largest from which steps of J still take it to zero as v reaches
    v_cmd (ramping a⁺ down to 0 adds dt·a⁺(a⁺/J + 1)/2 to v), within the acceleration limit and
    one tick's reach:

        a* = sign(e)·min(a_max, (J/2)(√(1 + 8|e|/(J dt)) − 1), |e|/dt);   a⁺ = a + clip(a* − a, −J, J)
        v⁺ = v + a⁺ dt;   p⁺ = p + ½(v + v⁺) dt

    (√(2 j_max |e|) for |e| ≫ J dt, the continuous law). The feed-forward η̈_d = a⁺ then changes
    by at most J a tick, so a braking setpoint ramps its deceleration in and out instead of
    stepping the thrust by M·a_max. With j_max = ∞ it is the acceleration-limited step
    v⁺ = v + clip(e, −a_max dt, a_max dt). A step that would carry v past v_cmd lands on it.
    """
    e = v_cmd - v
    mag = np.abs(e)
    reach = np.minimum(a_max, mag / dt)
    jd = j_max * dt
    finite = np.isfinite(jd)
    jf = np.where(finite, jd, 1.0)
    stop = 0.5 * jf * (np.sqrt(1.0 + 8.0 * mag / (jf * dt)) - 1.0)
    reach = np.where(finite, np.minimum(reach, stop), reach)
    a_new = a + clip(np.sign(e) * reach - a, -jd, jd)
    # the last step of a ramp-down lands on v_cmd instead of crossing it (a rounding of the plan)
    a_new = np.where((e - a_new * dt) * e < 0.0, e / dt, a_new)
    v_new = v + a_new * dt
    return p + 0.5 * (v + v_new) * dt, v_new, a_new


def approach_velocity(err: np.ndarray, target_v: np.ndarray, v_max: np.ndarray, a_max: np.ndarray,
                      k: float) -> np.ndarray:
    """Velocity command toward a target: v = v_t + sign(e)·min(v_max, √(2 a |e|), k|e|).

    The square-root branch stops at the target with deceleration a; the linear branch near the
    target avoids chatter (a first-order approach with rate k).
    """
    mag = np.minimum(np.minimum(v_max, np.sqrt(2.0 * a_max * np.abs(err))), k * np.abs(err))
    return clip(target_v + np.sign(err) * mag, -v_max - np.abs(target_v), v_max + np.abs(target_v))


def open_loop_wrench(settings: ModeSettings, mode: Mode, axes: np.ndarray) -> np.ndarray:
    """Body wrench [X, Y, Z, K, M, N] from shaped sticks (x, y, z, r) for the free axes of ``mode``."""
    x, y, z, r = axes
    f, m = settings.max_force_n, settings.max_moment_nm
    if mode == Mode.MANUAL:
        return np.array([x * f[0], y * f[1], z * f[2], 0.0, 0.0, r * m[2]])
    if mode == Mode.STABILIZE:
        return np.array([x * f[0], y * f[1], z * f[2], 0.0, 0.0, 0.0])
    if mode == Mode.ALT_HOLD:
        return np.array([x * f[0], y * f[1], 0.0, 0.0, 0.0, 0.0])
    return np.zeros(6)



def shape_setpoint(settings: ModeSettings, w: Working, p: np.ndarray, v: np.ndarray, a: np.ndarray,
                   eta: np.ndarray, eta_dot: np.ndarray, dt: float, t: float):
    """Move the setpoint (p, v, a) of the held axes for one tick of the active mode.

    Returns the new p, v, the acceleration applied (|a| within the limits and changing by at most
    the jerk limit a tick, also at a release capture, so η̈_d has no spike) and which stick
    groups are active. A release capture restarts the mode machine's thrust blend.
    """
    p, v = p.copy(), v.copy()
    mode = w.mode
    x, y, z, r = w.axes
    v_max, a_max, leash, k = settings.v_max, settings.a_max, settings.leash, settings.approach_gain_1_s
    v_cmd = np.zeros(6)
    active = (False, False, False)
    if mode in (Mode.STABILIZE, Mode.ALT_HOLD, Mode.POSHOLD):
        # roll/pitch toward level
        err = pose_error(np.zeros(6), p)
        v_cmd[3:5] = approach_velocity(err[3:5], np.zeros(2), v_max[3:5], a_max[3:5], k)[:]
        v_cmd[5] = r * settings.yaw_rate_rad_s
        active = (False, False, r != 0.0)
        if mode in (Mode.ALT_HOLD, Mode.POSHOLD):
            v_cmd[2] = z * settings.speed_z_m_s
            active = (False, z != 0.0, r != 0.0)
        if mode == Mode.POSHOLD:
            psi = eta[5]
            c, s = math.cos(psi), math.sin(psi)
            vn = np.array([c * x - s * y, s * x + c * y]) * settings.speed_xy_m_s
            n = float(np.hypot(*vn))
            if n > settings.speed_xy_m_s:
                vn *= settings.speed_xy_m_s / n
            v_cmd[0:2] = vn
            active = (x != 0.0 or y != 0.0, z != 0.0, r != 0.0)
    elif mode == Mode.SURFACE:
        target = p.copy()
        target[2] = settings.surface_z_m
        target[3:5] = 0.0
        err = pose_error(target, p)
        vm = v_max.copy()
        vm[2] = settings.surface_rate_m_s
        v_cmd = approach_velocity(err, np.zeros(6), vm, a_max, k)
        v_cmd[[0, 1, 5]] = 0.0  # hold x, y, heading (decelerate to rest)
    elif mode == Mode.GUIDED:
        if w.guided is None:
            v_cmd = np.zeros(6)
        else:
            # dead-reckon the setpoint with its own rate for guided_extrapolate_s, then freeze it
            age = max(t - w.guided_t, 0.0)
            tv = np.asarray(w.guided.eta_dot, dtype=float)
            target = np.asarray(w.guided.eta, dtype=float) + tv * min(age, settings.guided_extrapolate_s)
            if age >= settings.guided_extrapolate_s:
                tv = np.zeros(6)
            err = pose_error(target, p)
            v_cmd = approach_velocity(err, tv, v_max, a_max, k)
    lim = a_max.copy()
    prev = w.group_active
    sticks = mode in (Mode.STABILIZE, Mode.ALT_HOLD, Mode.POSHOLD)
    for g, idx in enumerate(STICK_GROUPS):
        if sticks and not active[g]:
            lim[idx] = settings.brake[idx]  # centred stick: come to rest at the brake deceleration
        if sticks and prev[g] and not active[g] and settings.capture_on_release:
            # released: the setpoint is where the vehicle is, moving as it moves, then brakes
            p[idx] = eta[idx]
            v[idx] = clip(eta_dot[idx], -v_max[idx], v_max[idx])
            w.set(blend_t0=t)  # the controller's error vanishes at once: the thrust blends over it
    if dt > 0:
        p_new, v_new, acc = rate_limited_step(p, v, a, v_cmd, lim, settings.jerk, dt)
    else:
        p_new, v_new, acc = p, v, a
    for g, idx in enumerate(STICK_GROUPS):
        if active[g]:  # leash while a stick moves the setpoint
            d = pose_error(p_new, eta)[idx]
            p_new[idx] = eta[idx] + clip(d, -leash[idx], leash[idx])
    return p_new, v_new, acc, active


#: stick groups: horizontal (x, y sticks → η x, y), vertical (z → z), yaw (r → ψ)
STICK_GROUPS = ([0, 1], [2], [5])
