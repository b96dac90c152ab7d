"""The supervisor's tunable settings as a live parameter table (served over MAVLink's parameter protocol).

ArduSub-like names: ``FS_GCS_ACTION`` and ``FS_GCS_TIMEOUT`` per failsafe (action codes of
:class:`~rov_hil.supervisor.types.Action`), ``PILOT_SPEED_XY`` and the other stick and setpoint
limits. The leak failsafe has ArduSub's own name and codes, ``FS_LEAK_ENABLE`` 0 disabled, 1 warn
only, 2 enter surface mode. An accepted value replaces the machine's frozen settings at once.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from rov_hil.contract.parameters import TunableParameter
from rov_hil.supervisor.machine import ModeMachine
from rov_hil.supervisor.types import LEAK_ENABLE_CODES, Action


def mode_parameters(machine: ModeMachine) -> list[TunableParameter]:
    """Failsafe and stick settings as a live parameter table (ArduSub-like names)."""
    out: list[TunableParameter] = []
    codes = [a.value for a in Action]
    for pname, fsname in (("FS_GCS", "gcs"), ("FS_PILOT", "pilot_input"), ("FS_EKF", "estimator"),
                          ("FS_ESC", "thruster"), ("FS_OVR", "overrun")):
        rule = getattr(machine.failsafe, fsname)
        out.append(TunableParameter(f"{pname}_ACTION", float(rule.action), min(codes), max(codes),
                                    _fs_setter(machine, fsname, "action"), f"failsafe {fsname} action code"))
        if fsname == "overrun":
            out.append(TunableParameter("FS_OVR_STREAK", float(rule.streak_ticks), 1.0, 100000.0,
                                        _fs_setter(machine, fsname, "streak_ticks"), "[ticks] overrun streak"))
        else:
            out.append(TunableParameter(f"{pname}_TIMEOUT", float(rule.timeout_s), 0.0, 120.0,
                                        _fs_setter(machine, fsname, "timeout_s"), f"[s] failsafe {fsname} timeout"))
    code = {a: c for c, a in LEAK_ENABLE_CODES.items()}[machine.failsafe.leak.action]
    out.append(TunableParameter("FS_LEAK_ENABLE", float(code), min(LEAK_ENABLE_CODES), max(LEAK_ENABLE_CODES),
                                _leak_setter(machine), "leak failsafe: 0 disabled, 1 warn only, 2 surface"))
    for name, attr, lo, hi in (("PILOT_SPEED_XY", "speed_xy_m_s", 0.01, 2.0),
                               ("PILOT_SPEED_Z", "speed_z_m_s", 0.01, 2.0),
                               ("PILOT_YAW_RATE", "yaw_rate_rad_s", 0.01, 3.0),
                               ("PILOT_ACCEL_XY", "accel_xy_m_s2", 0.01, 5.0),
                               ("PILOT_ACCEL_Z", "accel_z_m_s2", 0.01, 5.0),
                               ("PILOT_GAIN", "pilot_gain", 0.0, 1.0),
                               ("SURFACE_RATE", "surface_rate_m_s", 0.01, 1.0)):
        out.append(TunableParameter(name, float(getattr(machine.settings, attr)), lo, hi,
                                    _mode_setter(machine, attr), attr))
    return out


def _fs_setter(machine: ModeMachine, fsname: str, attr: str):
    def apply(value: float) -> None:
        rule = getattr(machine.failsafe, fsname)
        if attr in ("action", "streak_ticks"):
            if value != int(value):
                raise ValueError(f"{fsname} {attr} must be an integer, got {value}")
            value = Action(int(value)) if attr == "action" else int(value)
        machine.failsafe = replace(machine.failsafe, **{fsname: replace(rule, **{attr: value})})
    return apply


def _leak_setter(machine: ModeMachine):
    def apply(value: float) -> None:
        if value not in LEAK_ENABLE_CODES:
            raise ValueError(f"FS_LEAK_ENABLE must be 0, 1 or 2, got {value:g}")
        rule = replace(machine.failsafe.leak, action=LEAK_ENABLE_CODES[int(value)])
        machine.failsafe = replace(machine.failsafe, leak=rule)
    return apply


def _mode_setter(machine: ModeMachine, attr: str):
    def apply(value: float) -> None:
        change: dict[str, Any] = {attr: float(value)}
        machine.settings = replace(machine.settings, **change)
    return apply
