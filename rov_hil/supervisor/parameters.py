"""The supervisor's tunable settings as a live parameter table (served over MAVLink's parameter protocol).

ArduSub's names and codes wherever ArduSub has the setting: ``FS_GCS_ENABLE`` / ``FS_GCS_TIMEOUT``
(GCS heartbeat lost), ``FS_PILOT_INPUT`` / ``FS_PILOT_TIMEOUT`` (pilot input lost),
``FS_EKF_ACTION`` (estimator), ``FS_LEAK_ENABLE`` (0 disabled, 1 warn only, 2 enter surface mode).
The action codes are :class:`~rov_hil.supervisor.types.Action`'s, whose 0-4 are ArduSub's
FS_GCS_ENABLE values (0 disabled, 1 warn, 2 disarm, 3 depth hold, 4 surface) and whose 5-7 extend
them. Names of the project's own where ArduSub has no such setting: ``FS_EKF_TIMEOUT``,
``FS_ESC_ACTION`` / ``FS_ESC_TIMEOUT`` (thruster fault), ``FS_OVR_ACTION`` / ``FS_OVR_STREAK``
(control-loop overrun) and the stick and setpoint limits (``PILOT_SPEED_XY``, ...; SI units)
but for ArduSub's ``PILOT_ACCEL_Z``, in its cm/s². Codes and counts are integer parameters. An accepted value replaces the machine's frozen settings at once.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from rov_hil.contract.parameters import TunableParameter
from rov_hil.supervisor.machine import ModeMachine
from rov_hil.supervisor.types import LEAK_ENABLE_CODES, Action

#: failsafe (FailsafeSettings field) → (action parameter, timeout parameter); ArduSub's names where it has them
FAILSAFE_NAMES = {"gcs": ("FS_GCS_ENABLE", "FS_GCS_TIMEOUT"), "pilot_input": ("FS_PILOT_INPUT", "FS_PILOT_TIMEOUT"),
                  "estimator": ("FS_EKF_ACTION", "FS_EKF_TIMEOUT"), "thruster": ("FS_ESC_ACTION", "FS_ESC_TIMEOUT"),
                  "overrun": ("FS_OVR_ACTION", "FS_OVR_STREAK")}


def mode_parameters(machine: ModeMachine) -> list[TunableParameter]:
    """Failsafe and stick settings as a live parameter table (module docstring for the names)."""
    out: list[TunableParameter] = []
    codes = [a.value for a in Action]
    for fsname, (action, second) in FAILSAFE_NAMES.items():
        rule = getattr(machine.failsafe, fsname)
        out.append(TunableParameter(action, float(rule.action), min(codes), max(codes),
                                    _fs_setter(machine, fsname, "action"), f"failsafe {fsname} action code",
                                    integer=True))
        if fsname == "overrun":
            out.append(TunableParameter(second, float(rule.streak_ticks), 1.0, 100000.0,
                                        _fs_setter(machine, fsname, "streak_ticks"), "[ticks] overrun streak",
                                        integer=True))
        else:
            out.append(TunableParameter(second, float(rule.timeout_s), 0.0, 120.0,
                                        _fs_setter(machine, fsname, "timeout_s"), f"[s] failsafe {fsname} timeout"))
    code = {a: c for c, a in LEAK_ENABLE_CODES.items()}[machine.failsafe.leak.action]
    out.append(TunableParameter("FS_LEAK_ENABLE", float(code), min(LEAK_ENABLE_CODES), max(LEAK_ENABLE_CODES),
                                _leak_setter(machine), "leak failsafe: 0 disabled, 1 warn only, 2 surface",
                                integer=True))
    for name, attr, lo, hi in (("PILOT_SPEED_XY", "speed_xy_m_s", 0.01, 2.0),
                               ("PILOT_SPEED_Z", "speed_z_m_s", 0.01, 2.0),
                               ("PILOT_YAW_RATE", "yaw_rate_rad_s", 0.01, 3.0),
                               ("PILOT_ACCEL_XY", "accel_xy_m_s2", 0.01, 5.0),
                               ("PILOT_GAIN", "pilot_gain", 0.0, 1.0),
                               ("SURFACE_RATE", "surface_rate_m_s", 0.01, 1.0)):
        out.append(TunableParameter(name, float(getattr(machine.settings, attr)), lo, hi,
                                    _mode_setter(machine, attr), attr))
    # ArduSub's PILOT_ACCEL_Z, in its unit: cm/s²
    out.append(TunableParameter("PILOT_ACCEL_Z", 100.0 * machine.settings.accel_z_m_s2, 1.0, 500.0,
                                _mode_setter(machine, "accel_z_m_s2", 0.01), "[cm/s²] accel_z_m_s2"))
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


def _mode_setter(machine: ModeMachine, attr: str, scale: float = 1.0):
    def apply(value: float) -> None:
        change: dict[str, Any] = {attr: float(value) * scale}
        machine.settings = replace(machine.settings, **change)
    return apply
