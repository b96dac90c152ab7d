"""The operator link's telemetry: which message goes out how often, and how each is filled in.

:class:`StreamSchedule` holds one fixed-rate stream per MAVLink message, its default period
from the ``[operator]`` rates; a ground station changes one with ``MAV_CMD_SET_MESSAGE_INTERVAL``
(interval −1 stops it, 0 restores the default) as it does on ArduSub. The functions below send
one message each from the contract's payloads, in the units and "unknown" encodings of the
MAVLink common message set:

- ATTITUDE / ATTITUDE_QUATERNION from η's Euler angles (Fossen 2021 eq. 2.38, ZYX),
- LOCAL_POSITION_NED, and GLOBAL_POSITION_INT from a configured :class:`Origin` (flat earth
  about the origin, which is also HOME_POSITION and GPS_GLOBAL_ORIGIN),
- SCALED_PRESSURE2 from the depth (p = p_atm + ρ g z, the surface at NED z = 0): the water pressure,
  where ArduSub reports its external depth sensor (its second barometer; SCALED_PRESSURE is the
  enclosure's, which this vehicle does not measure),
- SYS_STATUS with the sensors' health from the estimate and MAV_SYS_STATUS_PREARM_CHECK healthy
  when an ARM would be accepted as far as the link can tell (:func:`prearm_ok`),
- BATTERY_STATUS and SYS_STATUS's battery fields as "unknown" (no battery is measured: cell
  voltages UINT16_MAX, current −1, remaining −1),
- AUTOPILOT_VERSION with the project's version as MAVLink's ``flight_sw_version`` word.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from rov_hil.errors import ConfigError
from rov_hil.kinematics import quaternion_zyx, rotation_zyx

EARTH_RADIUS_M = 6_378_137.0  # [m] WGS-84 equatorial radius (flat-earth offsets about the origin)
P_ATM_HPA = 1013.25  # [hPa] standard atmosphere at the surface
G = 9.80665  # [m/s²]
UINT16_MAX = 65535
INT16_MAX = 32767
SURFACE = 9  # ArduSub custom_mode
PWM_NEUTRAL, PWM_SPAN = 1500, 400  # [µs] SERVO_OUTPUT_RAW of a normalized command u: 1500 + 400 u

#: MAVLink messages the link streams, by the ``[operator]`` rate that sets their default period
STREAM_GROUPS = {
    "heartbeat_rate_hz": ("HEARTBEAT", "HOME_POSITION", "GPS_GLOBAL_ORIGIN"),
    "telemetry_rate_hz": ("ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT",
                          "VFR_HUD", "SERVO_OUTPUT_RAW", "NAMED_VALUE_FLOAT", "SCALED_PRESSURE2"),
    "sys_status_rate_hz": ("SYS_STATUS", "BATTERY_STATUS", "EXTENDED_SYS_STATE", "SYSTEM_TIME"),
}
MIN_INTERVAL_S = 0.01  # [s] fastest a ground station may ask a stream for (100 Hz)
MAX_INTERVAL_S = 100.0  # [s] slowest (longer: ask for it once with MAV_CMD_REQUEST_MESSAGE)


def message_id(name: str) -> int:
    """MAVLink message id of ``name`` (``"ATTITUDE"`` → 30)."""
    return int(getattr(mavlink, f"MAVLINK_MSG_ID_{name}"))


@dataclass
class _Stream:
    default: float  # [s]
    period: float | None  # [s]; None: stopped
    next_t: float = -math.inf


class StreamSchedule:
    """One fixed-rate stream per message id, without drift and without catch-up bursts.

    Parameters
    ----------
    periods : dict
        Message name → default period [s].
    """

    def __init__(self, periods: dict[str, float]):
        self._streams = {message_id(n): _Stream(float(p), float(p)) for n, p in periods.items()}

    def __contains__(self, msg_id: int) -> bool:
        return int(msg_id) in self._streams

    def due(self, name: str, t: float) -> bool:
        """Is ``name`` due at ``t`` [s]? If so its next time is set (after a gap it restarts)."""
        s = self._streams[message_id(name)]
        if s.period is None or t < s.next_t:
            return False
        n = s.next_t + s.period
        s.next_t = n if n > t else t + s.period
        return True

    def send_next_now(self, name: str) -> None:
        """Make ``name`` due at the next :meth:`due` (it restarts its schedule from there)."""
        self._streams[message_id(name)].next_t = -math.inf

    def set_interval(self, msg_id: float, interval_us: float) -> str | None:
        """MAV_CMD_SET_MESSAGE_INTERVAL: None when applied, else why not (the stream unchanged).

        ``interval_us`` −1 stops the stream, 0 restores its default, otherwise the period [µs]
        within [MIN_INTERVAL_S, MAX_INTERVAL_S].
        """
        s = self._streams.get(int(msg_id)) if math.isfinite(msg_id) and msg_id == int(msg_id) else None
        if s is None:
            return f"message {msg_id:g} is not streamed"
        if interval_us == -1:
            s.period = None
        elif interval_us == 0:
            s.period, s.next_t = s.default, -math.inf
        elif math.isfinite(interval_us) and MIN_INTERVAL_S <= interval_us * 1e-6 <= MAX_INTERVAL_S:
            s.period, s.next_t = interval_us * 1e-6, -math.inf
        else:
            return (f"interval {interval_us:g} us outside -1, 0 or "
                    f"[{MIN_INTERVAL_S * 1e6:.0f}, {MAX_INTERVAL_S * 1e6:.0f}] us")
        return None

    def interval_us(self, msg_id: float) -> int:
        """MESSAGE_INTERVAL's answer: the period [µs], −1 stopped, 0 not streamed."""
        s = self._streams.get(int(msg_id))
        if s is None:
            return 0
        return -1 if s.period is None else int(round(s.period * 1e6))


def default_periods(settings) -> dict[str, float]:
    """Message name → default period [s] from the ``[operator]`` rates."""
    return {name: 1.0 / getattr(settings, rate) for rate, names in STREAM_GROUPS.items() for name in names}


# --- where the vehicle is -------------------------------------------------------------------
@dataclass(frozen=True)
class Origin:
    """The geodetic point NED (0, 0, 0) stands for: HOME_POSITION and GPS_GLOBAL_ORIGIN.

    Attributes
    ----------
    lat_deg, lon_deg : float
        [deg] WGS-84.
    alt_m : float
        [m] above mean sea level of the NED origin (0: the origin is on the sea surface).
    """

    lat_deg: float = 43.0
    lon_deg: float = 5.0
    alt_m: float = 0.0

    def __post_init__(self):
        if not (math.isfinite(self.lat_deg) and -89.0 <= self.lat_deg <= 89.0):
            raise ConfigError(f"operator.origin_lat_deg must be in [-89, 89], got {self.lat_deg!r}")
        if not (math.isfinite(self.lon_deg) and -180.0 <= self.lon_deg <= 180.0):
            raise ConfigError(f"operator.origin_lon_deg must be in [-180, 180], got {self.lon_deg!r}")
        if not (math.isfinite(self.alt_m) and -12000.0 <= self.alt_m <= 10000.0):
            raise ConfigError(f"operator.origin_alt_m must be in [-12000, 10000] m, got {self.alt_m!r}")

    def geodetic(self, north: float, east: float, down: float) -> tuple[int, int, int]:
        """(lat, lon [degE7], alt [mm MSL]) of a NED offset [m], flat earth about the origin."""
        lat = self.lat_deg + math.degrees(north / EARTH_RADIUS_M)
        lon = self.lon_deg + math.degrees(east / (EARTH_RADIUS_M * math.cos(math.radians(self.lat_deg))))
        lon = (lon + 180.0) % 360.0 - 180.0
        return int(round(lat * 1e7)), int(round(lon * 1e7)), int(round((self.alt_m - down) * 1000.0))


def velocity_ned(e) -> np.ndarray:
    """[m/s] the estimate's linear velocity in NED: R^n_b(Θ) ν₁."""
    return rotation_zyx(*(float(a) for a in e.eta[3:6])) @ np.asarray(e.nu[0:3], dtype=float)


def prearm_ok(e, st) -> bool:
    """The link's view of whether an ARM would be accepted now (MAV_SYS_STATUS_PREARM_CHECK): a
    healthy estimate, no failsafe active and not in SURFACE. The mode machine decides; a stick off
    centre can still refuse."""
    return e is not None and e.health == 0 and st is not None and st.failsafe == 0 and st.mode != SURFACE


def pressure_hpa(depth_m: float, water_density_kg_m3: float) -> float:
    """[hPa] absolute pressure at ``depth_m`` below the surface: p = p_atm + ρ g z (z < 0: in air)."""
    return P_ATM_HPA + water_density_kg_m3 * G * max(depth_m, 0.0) / 100.0


def flight_sw_version(version: str) -> int:
    """MAVLink's ``flight_sw_version``: major, minor, patch, type bytes (FIRMWARE_VERSION_TYPE).

    A release is OFFICIAL; a PEP 440 pre-release ``aN`` / ``bN`` / ``rcN`` is ALPHA / BETA / RC;
    anything else after the numbers (``.devN``, a local ``+...``) is DEV.
    """
    m = re.match(r"^(\d+)\.(\d+)(?:\.(\d+))?(.*)$", version)
    if m is None:
        return 0
    major, minor, patch = (min(int(g or 0), 255) for g in m.groups()[:3])
    pre = re.fullmatch(r"(a|b|rc)\d*", m.group(4))
    kind = (mavlink.FIRMWARE_VERSION_TYPE_OFFICIAL if not m.group(4) else
            {"a": mavlink.FIRMWARE_VERSION_TYPE_ALPHA, "b": mavlink.FIRMWARE_VERSION_TYPE_BETA,
             "rc": mavlink.FIRMWARE_VERSION_TYPE_RC}[pre.group(1)] if pre else mavlink.FIRMWARE_VERSION_TYPE_DEV)
    return (major << 24) | (minor << 16) | (patch << 8) | kind


# --- senders (one message each) -------------------------------------------------------------
def send_attitude(mav, ms: int, e) -> None:
    mav.attitude_send(ms, *(float(a) for a in e.eta[3:6]), *(float(a) for a in e.nu[3:6]))


def send_local_position(mav, ms: int, e, vn: np.ndarray) -> None:
    mav.local_position_ned_send(ms, *(float(a) for a in e.eta[0:3]), *(float(a) for a in vn))


def send_vfr_hud(mav, e, vn: np.ndarray, cmd) -> None:
    """Speeds, heading [deg], throttle = mean |u| [%] while armed, alt = −z, climb = −ż."""
    u, v = float(e.nu[0]), float(e.nu[1])
    heading = int(round(math.degrees(float(e.eta[5])))) % 360
    throttle = 0
    if cmd is not None and cmd.armed:
        throttle = int(round(min(float(np.mean(np.abs(cmd.normalized))), 1.0) * 100))
    mav.vfr_hud_send(float(np.hypot(u, v)), float(np.hypot(vn[0], vn[1])), heading, throttle,
                     -float(e.eta[2]), -float(vn[2]))


def send_servo_output(mav, t: float, cmd) -> None:
    """The eight thruster commands as PWM, neutral while disarmed whatever the array holds."""
    n = np.clip(np.asarray(cmd.normalized, dtype=float), -1.0, 1.0)
    pwm = [int(round(PWM_NEUTRAL + PWM_SPAN * x)) if cmd.armed else PWM_NEUTRAL for x in n[:8]]
    pwm += [0] * (16 - len(pwm))
    mav.servo_output_raw_send(int(t * 1e6) & 0xFFFFFFFF, 0, *pwm)


def send_named_values(mav, ms: int, st) -> None:
    """ρ̂0..2 and ‖s‖ of the controller (NAMED_VALUE_FLOAT rho0, rho1, rho2, s_norm)."""
    for name, value in (("rho0", st.rho[0]), ("rho1", st.rho[1]), ("rho2", st.rho[2]), ("s_norm", st.s_norm)):
        mav.named_value_float_send(ms, name.encode("ascii"), float(value))


def send_sys_status(mav, e, st, dropped: int, packets: int) -> None:
    """Sensor health from the estimate's flags, the pre-arm check, load = compute/period [‰], the
    link's drop rate (``dropped`` of ``packets``) and the battery as "unknown"."""
    gyro, accel, pressure = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO, mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL,
                             mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE)
    ahrs, motors = mavlink.MAV_SYS_STATUS_AHRS, mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    prearm = mavlink.MAV_SYS_STATUS_PREARM_CHECK
    present = gyro | accel | pressure | ahrs | motors | prearm
    # no fence: its health bit set as ArduPilot does (MAVProxy reports a breach otherwise)
    health = present | mavlink.MAV_SYS_STATUS_GEOFENCE
    if e is not None:
        if e.sensor_flags & 0b010:
            health &= ~(gyro | accel)
        if e.sensor_flags & 0b100:
            health &= ~pressure
        if e.health != 0:
            health &= ~ahrs
    else:
        health &= ~ahrs
    if not prearm_ok(e, st):
        health &= ~prearm
    load = 0
    if st is not None and st.period > 0:
        load = int(min(st.compute / st.period, 1.0) * 1000)
    packets = max(packets, 1)
    # battery not measured: voltage UINT16_MAX, current -1, remaining -1 (the spec's "unknown")
    mav.sys_status_send(present, present, health, load, UINT16_MAX, -1, -1,
                        min(int(10000 * dropped / packets), 10000), min(dropped, 65535), 0, 0, 0, 0)


def send_attitude_quaternion(mav, ms: int, e) -> None:
    phi, theta, psi = (float(a) for a in e.eta[3:6])
    p, q, r = (float(a) for a in e.nu[3:6])
    mav.attitude_quaternion_send(ms, *quaternion_zyx(phi, theta, psi), p, q, r)


def send_global_position(mav, ms: int, e, origin: Origin, vn: np.ndarray) -> None:
    """GLOBAL_POSITION_INT: position from the origin, velocity [cm/s] NED, heading [cdeg]."""
    n, east, d = (float(a) for a in e.eta[0:3])
    lat, lon, alt = origin.geodetic(n, east, d)
    cms = [int(np.clip(round(100.0 * float(v)), -INT16_MAX, INT16_MAX)) for v in vn]
    hdg = int(round(math.degrees(float(e.eta[5])) * 100.0)) % 36000
    mav.global_position_int_send(ms, lat, lon, alt, int(round(-d * 1000.0)), *cms, hdg)


def send_home(mav, origin: Origin, time_usec: int) -> None:
    lat, lon, alt = origin.geodetic(0.0, 0.0, 0.0)
    mav.home_position_send(lat, lon, alt, 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, time_usec)


def send_origin(mav, origin: Origin, time_usec: int) -> None:
    lat, lon, alt = origin.geodetic(0.0, 0.0, 0.0)
    mav.gps_global_origin_send(lat, lon, alt, time_usec)


def send_scaled_pressure2(mav, ms: int, e, water_density_kg_m3: float) -> None:
    """Temperature is not measured: 0, as the field has no "unknown" value."""
    mav.scaled_pressure2_send(ms, pressure_hpa(float(e.eta[2]), water_density_kg_m3), 0.0, 0, 0)


def send_battery_unknown(mav) -> None:
    """BATTERY_STATUS of a battery nothing measures, in the spec's "unknown" encoding."""
    mav.battery_status_send(0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_UNKNOWN, INT16_MAX,
                            [UINT16_MAX] * 10, -1, -1, -1, -1)


def send_extended_sys_state(mav, armed: bool) -> None:
    """Landed state as ground stations read it: disarmed ON_GROUND, armed IN_AIR (underway)."""
    landed = mavlink.MAV_LANDED_STATE_IN_AIR if armed else mavlink.MAV_LANDED_STATE_ON_GROUND
    mav.extended_sys_state_send(mavlink.MAV_VTOL_STATE_UNDEFINED, landed)


def send_autopilot_version(mav, version: str, uid: int) -> None:
    caps = (mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
            | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
            | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
            | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT)
    mav.autopilot_version_send(caps, flight_sw_version(version), 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
                               int(uid) & 0xFFFFFFFFFFFFFFFF)
