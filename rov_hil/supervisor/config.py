"""Supervisor settings (modes, sticks, setpoint shaping, failsafes) and their loading from an operator config.

The TOML tables are ``[modes]``, ``[failsafe.*]`` and the allow-list of ``[operator]``
(``config/operator/default.toml`` documents every key with its unit).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from functools import cached_property
from typing import Any

import numpy as np

from rov_hil.config import Section, find_config, parse_toml
from rov_hil.errors import ConfigError
from rov_hil.supervisor.types import ALLOWED_ACTIONS, FAILSAFE_ORDER, Action, Mode

@dataclass(frozen=True)
class FailsafeRule:
    """One failsafe: the condition must last ``timeout_s`` [s], then ``action`` runs."""

    timeout_s: float
    action: Action


@dataclass(frozen=True)
class OverrunRule:
    """Control-loop overrun failsafe: ``streak_ticks`` consecutive late ticks, then ``action``."""

    streak_ticks: int
    action: Action


@dataclass(frozen=True)
class LeakRule:
    """Leak failsafe (ArduSub FS_LEAK_ENABLE): ``action`` on the first wet reading, no timeout, latched."""

    action: Action


@dataclass(frozen=True)
class FailsafeSettings:
    """All failsafes (``[failsafe.*]`` of ``config/operator/*.toml``)."""

    gcs: FailsafeRule = FailsafeRule(5.0, Action.POSHOLD)
    pilot_input: FailsafeRule = FailsafeRule(3.0, Action.NEUTRAL)
    estimator: FailsafeRule = FailsafeRule(0.5, Action.MANUAL)
    thruster: FailsafeRule = FailsafeRule(0.5, Action.WARN)
    overrun: OverrunRule = OverrunRule(100, Action.DISARM)
    leak: LeakRule = LeakRule(Action.SURFACE)
    thruster_count: int = 8

    def __post_init__(self):
        for name in FAILSAFE_ORDER:
            rule = getattr(self, name)
            if rule.action not in ALLOWED_ACTIONS[name]:
                allowed = ", ".join(sorted(a.name.lower() for a in ALLOWED_ACTIONS[name]))
                raise ConfigError(f"failsafe.{name}.action {rule.action.name.lower()!r} is not one of {allowed}")
            if isinstance(rule, FailsafeRule) and not (math.isfinite(rule.timeout_s) and rule.timeout_s >= 0):
                raise ConfigError(f"failsafe.{name}.timeout_s must be a finite number ≥ 0, got {rule.timeout_s!r}")
        if self.overrun.streak_ticks < 1:
            raise ConfigError(f"failsafe.overrun.streak_ticks must be ≥ 1, got {self.overrun.streak_ticks!r}")
        if not 1 <= self.thruster_count <= 16:
            raise ConfigError(f"failsafe.thruster.count must be in 1..16, got {self.thruster_count!r}")


@dataclass(frozen=True)
class ModeSettings:
    """Mode behaviour (``[modes]`` of ``config/operator/*.toml``); SI units, per-axis where noted."""

    initial_mode: Mode = Mode.MANUAL
    max_force_n: np.ndarray = field(default_factory=lambda: np.array([60.0, 60.0, 80.0]))  # [N] X, Y, Z at full stick
    max_moment_nm: np.ndarray = field(default_factory=lambda: np.array([10.0, 10.0, 10.0]))  # [N·m] K, M, N
    pilot_gain: float = 1.0  # [-] scale on every stick
    stick_deadband: float = 0.05  # [-] |stick| below this is centre; the rest is rescaled to 0..1
    speed_xy_m_s: float = 0.3  # [m/s] setpoint speed at full stick, horizontal (POSHOLD, GUIDED)
    speed_z_m_s: float = 0.2  # [m/s] vertical (ALT_HOLD, POSHOLD, GUIDED)
    yaw_rate_rad_s: float = 0.5  # [rad/s] heading rate at full yaw stick
    accel_xy_m_s2: float = 0.5  # [m/s²] setpoint acceleration limit, horizontal
    accel_z_m_s2: float = 0.5  # [m/s²] vertical
    accel_yaw_rad_s2: float = 1.0  # [rad/s²] heading
    brake_xy_m_s2: float = 2.0  # [m/s²] setpoint deceleration with the stick centred, horizontal
    brake_z_m_s2: float = 2.0  # [m/s²] vertical
    brake_yaw_rad_s2: float = 4.0  # [rad/s²] heading
    jerk_xy_m_s3: float = 40.0  # [m/s³] setpoint jerk limit, horizontal (inf: acceleration steps)
    jerk_z_m_s3: float = 40.0  # [m/s³] vertical
    jerk_yaw_rad_s3: float = 80.0  # [rad/s³] heading
    level_rate_rad_s: float = 0.3  # [rad/s] roll/pitch setpoint rate toward level on mode entry
    level_accel_rad_s2: float = 1.0  # [rad/s²]
    leash_xy_m: float = 0.3  # [m] max setpoint lead over the estimate while a stick moves it
    leash_z_m: float = 0.3  # [m]
    leash_yaw_rad: float = 0.5  # [rad]
    approach_gain_1_s: float = 1.0  # [1/s] linear part of the GUIDED/SURFACE approach near the target
    guided_extrapolate_s: float = 1.0  # [s] a GUIDED setpoint is dead-reckoned with its η̇ this long
    surface_z_m: float = 0.0  # [m] NED z the SURFACE mode ascends to
    surface_rate_m_s: float = 0.2  # [m/s] ascent rate in SURFACE
    capture_on_release: bool = True  # stick back to centre → setpoint captured at the estimate
    stick_override: bool = True  # stick input in AUTO/GUIDED hands over to POSHOLD
    stick_override_threshold: float = 0.3  # [-] |stick| (after deadband) that counts as override
    blend_time_s: float = 0.5  # [s] the thrust blends over this after a mode change or arming
    require_centred_sticks: bool = True  # refuse arming with a stick off centre
    arming_modes: frozenset = frozenset({Mode.MANUAL, Mode.STABILIZE, Mode.ALT_HOLD, Mode.POSHOLD,
                                         Mode.GUIDED, Mode.AUTO})
    manual_modes: frozenset = frozenset({Mode.MANUAL, Mode.STABILIZE, Mode.ALT_HOLD, Mode.POSHOLD})
    allowed_sources: frozenset = frozenset({1, 245, 255})  # MAVLink system ids that may arm / change mode
    dt_max_s: float = 0.1  # [s] a longer gap between ticks is integrated as this (no jumps)

    def __post_init__(self):
        for name in ("max_force_n", "max_moment_nm"):
            a = np.asarray(getattr(self, name), dtype=float)
            if a.shape != (3,) or not np.all(np.isfinite(a)) or np.any(a < 0):
                raise ConfigError(f"modes.{name}: expected 3 finite values ≥ 0, got {getattr(self, name)!r}")
            object.__setattr__(self, name, a.copy())
        positive = ("speed_xy_m_s", "speed_z_m_s", "yaw_rate_rad_s", "accel_xy_m_s2", "accel_z_m_s2",
                    "accel_yaw_rad_s2", "brake_xy_m_s2", "brake_z_m_s2", "brake_yaw_rad_s2", "level_rate_rad_s",
                    "level_accel_rad_s2", "leash_xy_m", "leash_z_m",
                    "leash_yaw_rad", "approach_gain_1_s", "surface_rate_m_s", "dt_max_s")
        for name in positive:
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"modes.{name} must be a finite number > 0, got {v!r}")
        for name in ("jerk_xy_m_s3", "jerk_z_m_s3", "jerk_yaw_rad_s3"):
            v = getattr(self, name)
            if not v > 0:  # inf allowed: no jerk limit
                raise ConfigError(f"modes.{name} must be a number > 0 (inf: no limit), got {v!r}")
        for name in ("pilot_gain", "guided_extrapolate_s", "blend_time_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"modes.{name} must be a finite number ≥ 0, got {v!r}")
        if not 0 <= self.stick_deadband < 1:
            raise ConfigError(f"modes.stick_deadband must be in [0, 1), got {self.stick_deadband!r}")
        if not 0 < self.stick_override_threshold <= 1:
            raise ConfigError("modes.stick_override_threshold must be in (0, 1], "
                              f"got {self.stick_override_threshold!r}")
        if not math.isfinite(self.surface_z_m):
            raise ConfigError(f"modes.surface_z_m must be finite, got {self.surface_z_m!r}")
        for name in ("allowed_sources",):
            ids = getattr(self, name)
            if not all(isinstance(i, int) and 1 <= i <= 255 for i in ids):
                raise ConfigError(f"modes.{name}: system ids must be integers in 1..255, got {sorted(ids)!r}")

    # per-axis limit vectors, η order (cached; read-only)
    @cached_property
    def v_max(self) -> np.ndarray:
        return np.array([self.speed_xy_m_s, self.speed_xy_m_s, self.speed_z_m_s,
                         self.level_rate_rad_s, self.level_rate_rad_s, self.yaw_rate_rad_s])

    @cached_property
    def a_max(self) -> np.ndarray:
        return np.array([self.accel_xy_m_s2, self.accel_xy_m_s2, self.accel_z_m_s2,
                         self.level_accel_rad_s2, self.level_accel_rad_s2, self.accel_yaw_rad_s2])

    @cached_property
    def brake(self) -> np.ndarray:
        return np.array([self.brake_xy_m_s2, self.brake_xy_m_s2, self.brake_z_m_s2,
                         self.level_accel_rad_s2, self.level_accel_rad_s2, self.brake_yaw_rad_s2])

    @cached_property
    def jerk(self) -> np.ndarray:
        return np.array([self.jerk_xy_m_s3, self.jerk_xy_m_s3, self.jerk_z_m_s3, math.inf, math.inf,
                         self.jerk_yaw_rad_s3])

    @cached_property
    def leash(self) -> np.ndarray:
        return np.array([self.leash_xy_m, self.leash_xy_m, self.leash_z_m, math.inf, math.inf, self.leash_yaw_rad])


@dataclass(frozen=True)
class OperatorConfig:
    """The mode and failsafe settings of one ``config/operator/<name>.toml``."""

    source: str
    modes: ModeSettings
    failsafe: FailsafeSettings



def _action(sec: Section, key: str, default: Action) -> Action:
    raw = sec.string(key, default.name.lower())
    try:
        return Action[raw.upper()]
    except KeyError:
        names = ", ".join(a.name.lower() for a in Action)
        raise ConfigError(f"{sec.label}: {sec.path}.{key}: {raw!r} is not one of {names}") from None


def _mode(sec: Section, key: str, default: Mode) -> Mode:
    raw = sec.string(key, default.name)
    try:
        return Mode[raw.upper()]
    except KeyError:
        names = ", ".join(m.name for m in Mode)
        raise ConfigError(f"{sec.label}: {sec.path}.{key}: {raw!r} is not one of {names}") from None


def _modes_list(sec: Section, key: str, default: frozenset) -> frozenset:
    raw = sec.raw(key, None)
    if raw is None:
        return default
    if not isinstance(raw, list) or not all(isinstance(x, str) for x in raw):
        raise ConfigError(f"{sec.label}: {sec.path}.{key}: expected a list of mode names, got {raw!r}")
    out = set()
    for x in raw:
        try:
            out.add(Mode[x.upper()])
        except KeyError:
            raise ConfigError(f"{sec.label}: {sec.path}.{key}: unknown mode {x!r}") from None
    return frozenset(out)


def _sysids(sec: Section, key: str, default) -> frozenset:
    raw = sec.raw(key, list(default))
    if not isinstance(raw, list) or not all(isinstance(i, int) and not isinstance(i, bool) and 1 <= i <= 255
                                            for i in raw):
        raise ConfigError(f"{sec.label}: {sec.path}.{key}: expected system ids in 1..255, got {raw!r}")
    return frozenset(raw)


_MODE_KEYS = frozenset({
    "initial_mode", "max_force_N", "max_moment_Nm", "arming_modes", "manual_modes", "pilot_gain", "stick_deadband",
    "speed_xy_m_s", "speed_z_m_s", "yaw_rate_rad_s", "accel_xy_m_s2", "accel_z_m_s2", "accel_yaw_rad_s2",
    "brake_xy_m_s2", "brake_z_m_s2", "brake_yaw_rad_s2", "jerk_xy_m_s3", "jerk_z_m_s3", "jerk_yaw_rad_s3",
    "level_rate_rad_s", "level_accel_rad_s2", "leash_xy_m", "leash_z_m", "leash_yaw_rad", "approach_gain_1_s",
    "guided_extrapolate_s", "surface_z_m", "surface_rate_m_s", "stick_override_threshold", "blend_time_s",
    "dt_max_s", "capture_on_release", "stick_override", "require_centred_sticks"})
_FAILSAFE_KEYS = {"gcs": {"timeout_s", "action"}, "pilot_input": {"timeout_s", "action"},
                  "estimator": {"timeout_s", "action"}, "thruster": {"timeout_s", "action", "count"},
                  "overrun": {"streak_ticks", "action"}, "leak": {"action"}}


def mode_settings_from(root: Section) -> tuple[ModeSettings, FailsafeSettings]:
    """Read ``[modes]``, ``[failsafe.*]`` and the allow-list of ``[operator]`` from a parsed file.

    Unknown keys are errors (a misspelt timeout must not silently fall back to its default).
    """
    d = ModeSettings()
    m = root.section("modes", required=False)
    m.check_keys(_MODE_KEYS)
    root.section("failsafe", required=False).check_keys(_FAILSAFE_KEYS)
    for name, keys in _FAILSAFE_KEYS.items():
        root.section("failsafe", required=False).section(name, required=False).check_keys(keys)
    op = root.section("operator", required=False)
    vehicle_sysid = int(op.number("sysid", 1, lo=1, hi=255))
    gcs = _sysids(op, "gcs_sysids", [255, 245])
    kw: dict[str, Any] = dict(
        initial_mode=_mode(m, "initial_mode", d.initial_mode),
        max_force_n=m.array("max_force_N", (3,), default=d.max_force_n.tolist(), lo=0.0),
        max_moment_nm=m.array("max_moment_Nm", (3,), default=d.max_moment_nm.tolist(), lo=0.0),
        arming_modes=_modes_list(m, "arming_modes", d.arming_modes),
        manual_modes=_modes_list(m, "manual_modes", d.manual_modes),
        allowed_sources=frozenset(gcs | {vehicle_sysid}),
    )
    for attr in ("pilot_gain", "stick_deadband", "speed_xy_m_s", "speed_z_m_s", "yaw_rate_rad_s", "accel_xy_m_s2",
                 "accel_z_m_s2", "accel_yaw_rad_s2", "brake_xy_m_s2", "brake_z_m_s2", "brake_yaw_rad_s2",
                 "jerk_xy_m_s3", "jerk_z_m_s3", "jerk_yaw_rad_s3",
                 "level_rate_rad_s", "level_accel_rad_s2", "leash_xy_m",
                 "leash_z_m", "leash_yaw_rad", "approach_gain_1_s", "guided_extrapolate_s", "surface_z_m",
                 "surface_rate_m_s", "stick_override_threshold", "blend_time_s", "dt_max_s"):
        kw[attr] = m.number(attr, getattr(d, attr)) if m.has(attr) else getattr(d, attr)
    for attr in ("capture_on_release", "stick_override", "require_centred_sticks"):
        kw[attr] = m.boolean(attr, getattr(d, attr)) if m.has(attr) else getattr(d, attr)
    try:
        modes = ModeSettings(**kw)
    except ConfigError as exc:
        raise ConfigError(f"{root.label}: {exc}") from None

    dfs = FailsafeSettings()
    f = root.section("failsafe", required=False)
    rules: dict[str, Any] = {}
    for name in ("gcs", "pilot_input", "estimator", "thruster"):
        sec = f.section(name, required=False)
        drule = getattr(dfs, name)
        rules[name] = FailsafeRule(sec.number("timeout_s", drule.timeout_s, lo=0.0),
                                   _action(sec, "action", drule.action))
    osec = f.section("overrun", required=False)
    streak = osec.number("streak_ticks", dfs.overrun.streak_ticks, lo=1)
    if streak != int(streak):
        raise ConfigError(f"{root.label}: failsafe.overrun.streak_ticks must be an integer, got {streak}")
    rules["overrun"] = OverrunRule(int(streak), _action(osec, "action", dfs.overrun.action))
    rules["leak"] = LeakRule(_action(f.section("leak", required=False), "action", dfs.leak.action))
    count = f.section("thruster", required=False).number("count", dfs.thruster_count, lo=1, hi=16)
    try:
        failsafe = FailsafeSettings(**rules, thruster_count=int(count))
    except ConfigError as exc:
        raise ConfigError(f"{root.label}: {exc}") from None
    return modes, failsafe


def load_operator_config(name_or_path: str | Path = "default") -> OperatorConfig:
    """Load ``config/operator/<name>.toml`` (or a file path): the mode and failsafe settings.

    Raises
    ------
    ConfigError
        Naming the file, the dotted field and the offending value.
    """
    label, text = find_config(name_or_path, "operator")
    root = Section(parse_toml(label, text), "", label)
    root.check_keys({"modes", "failsafe", "operator"})
    modes, failsafe = mode_settings_from(root)
    return OperatorConfig(label, modes, failsafe)
