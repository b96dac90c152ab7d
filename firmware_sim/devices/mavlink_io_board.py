"""A simulated MAVLink I/O board: thruster commands in, PWM outputs and ``SERVO_OUTPUT_RAW`` out.

It stands for an ArduPilot-style board whose outputs the stack drives directly. It accepts both
command forms the driver sends:

- ``SET_ACTUATOR_CONTROL_TARGET`` (group 0): output of thruster i = ``controls[ch_i − 1]``, −1..1;
- ``RC_CHANNELS_OVERRIDE``: pulse ``chan{ch_i}_raw`` µs (1100..1900); ``UINT16_MAX`` (1..8) or 0
  (9..18) leaves a channel as it is, 0 on channels 1..8 releases it to neutral;

addressed to its system/component id (or broadcast 0). Without a command for ``command_timeout_s``
every output goes to neutral, as a board's failsafe does. It publishes ``HEARTBEAT`` every second and
``SERVO_OUTPUT_RAW`` at ``servo_output_rate_hz``. Malformed or foreign input is counted and dropped.

The simulator steps it with its own time::

    board = MavlinkIoBoard(UdpEndpoint())          # driver: bus.mavlink.url = board.endpoint.url
    every tick: board.step(t); plant.set_command(board.outputs(t))
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from drivers.failures import DropCounter
from rov_hil.allocation.thruster_map import PWM_NEUTRAL_US, normalized_to_pwm, pwm_to_normalized

N_THRUSTERS = 8
UINT16_MAX = 65535


class _EndpointFile:
    def __init__(self, endpoint):
        self.endpoint = endpoint
        self.enabled = True

    def write(self, data: bytes) -> None:
        if self.enabled:
            self.endpoint.write(data)


class MavlinkIoBoard:
    """Simulated I/O board (see the module docstring).

    Parameters
    ----------
    endpoint : UdpEndpoint or PtySerialEndpoint
        Its link to the driver.
    channels : sequence of int
        Output channel (1-based) of thruster i.
    system_id, component_id : int
        The board's MAVLink ids.
    command_timeout_s : float
        [s] outputs go neutral when the last command is older.
    servo_output_rate_hz : float
        [Hz] SERVO_OUTPUT_RAW rate.
    """

    def __init__(self, endpoint, *, channels=tuple(range(1, N_THRUSTERS + 1)), system_id: int = 1,
                 component_id: int = 1, command_timeout_s: float = 0.5, servo_output_rate_hz: float = 50.0,
                 heartbeat_period_s: float = 1.0):
        self.endpoint = endpoint
        self.channels = tuple(int(c) for c in channels)
        self.system_id, self.component_id = system_id, component_id
        self.command_timeout_s = command_timeout_s
        self.servo_output_rate_hz = servo_output_rate_hz
        self.heartbeat_period_s = heartbeat_period_s
        self.drops = DropCounter()
        self.commands_received = 0
        self.powered = True  # fault hook: off = neutral outputs and no reports
        self._file = _EndpointFile(endpoint)
        self._tx = mavlink.MAVLink(self._file, srcSystem=system_id, srcComponent=component_id)
        self._rx = self._parser()
        self._pwm = np.full(N_THRUSTERS, PWM_NEUTRAL_US)
        self._t_cmd = -math.inf
        self._t_servo = -math.inf
        self._t_heartbeat = -math.inf
        self._t = 0.0

    @staticmethod
    def _parser() -> mavlink.MAVLink:
        p = mavlink.MAVLink(None)
        p.robust_parsing = True
        return p

    # --- stepping -------------------------------------------------------------------------------
    def step(self, t: float) -> int:
        """Take every packet the driver sent, apply commands, send reports due at ``t``.

        Returns
        -------
        int
            Commands accepted in this step.
        """
        self._t = t
        before = self.commands_received
        for chunk in self.endpoint.receive():
            self.ingest_bytes(t, chunk)
        self._file.enabled = self.powered
        if t - self._t_heartbeat >= self.heartbeat_period_s - 1e-9:
            self._t_heartbeat = t
            self._tx.heartbeat_send(mavlink.MAV_TYPE_SUBMARINE, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0,
                                    mavlink.MAV_STATE_ACTIVE)
        if t - self._t_servo >= 1.0 / self.servo_output_rate_hz - 1e-9:
            self._t_servo = t
            raw = [0] * 16
            pwm = self.pwm(t)
            for i, ch in enumerate(self.channels):
                if ch <= 16:
                    raw[ch - 1] = int(round(pwm[i]))
            self._tx.servo_output_raw_send(int(t * 1e6) & 0xFFFFFFFF, 0, *raw)
        return self.commands_received - before

    def publish_time_sync(self, t: float) -> None:
        """Send ``SYSTEM_TIME`` with ``time_unix_usec`` = ``t`` [s] in µs (the simulation's epoch is 0):
        in lockstep it closes the board's messages of the tick at ``t`` (:mod:`drivers.node`)."""
        self._file.enabled = self.powered
        self._tx.system_time_send(int(round(t * 1e6)), int(round(t * 1e3)) & 0xFFFFFFFF)

    def pwm(self, t: float | None = None) -> np.ndarray:
        """Pulse width [µs] of each thruster output at ``t`` (neutral when off or timed out)."""
        t = self._t if t is None else t
        if not self.powered or t - self._t_cmd > self.command_timeout_s:
            return np.full(N_THRUSTERS, PWM_NEUTRAL_US)
        return self._pwm.copy()

    @property
    def t_command(self) -> float:
        """[s] the board's time of the newest command it obeyed (−inf before the first)."""
        return self._t_cmd

    def outputs(self, t: float | None = None) -> np.ndarray:
        """Normalized output −1..1 of each thruster at ``t``."""
        return pwm_to_normalized(self.pwm(t))

    # --- input ----------------------------------------------------------------------------------
    def ingest_bytes(self, t: float, data: bytes) -> None:
        """Parse one datagram or stream chunk. Never raises."""
        try:
            msgs = self._rx.parse_buffer(data) or []
        except (mavlink.MAVError, ValueError, IndexError, TypeError):
            self.drops.drop("bad_packet")
            self._rx = self._parser()
            msgs = []
        for msg in msgs:
            self._on_message(t, msg)
        if self.endpoint.datagrams and self._rx.buf_len() > 0:
            self.drops.drop("partial")
            self._rx = self._parser()

    def _addressed(self, msg) -> bool:
        return msg.target_system in (0, self.system_id) and msg.target_component in (0, self.component_id)

    def _on_message(self, t: float, msg) -> None:
        if isinstance(msg, mavlink.MAVLink_bad_data):
            self.drops.drop("bad_data")
            return
        if isinstance(msg, mavlink.MAVLink_unknown):
            self.drops.drop("unknown_msg")
            return
        if not self.powered:
            return
        mid = msg.get_msgId()
        if mid == mavlink.MAVLINK_MSG_ID_SET_ACTUATOR_CONTROL_TARGET:
            if not self._addressed(msg) or msg.group_mlx != 0:
                self.drops.drop("not_for_us")
                return
            controls = np.asarray(msg.controls, dtype=float)
            if not np.all(np.isfinite(controls)):
                self.drops.drop("nonfinite")
                return
            self._pwm = normalized_to_pwm(np.array([controls[ch - 1] if ch <= 8 else 0.0 for ch in self.channels]))
        elif mid == mavlink.MAVLINK_MSG_ID_RC_CHANNELS_OVERRIDE:
            if not self._addressed(msg):
                self.drops.drop("not_for_us")
                return
            pwm = self._pwm.copy()
            for i, ch in enumerate(self.channels):
                v = int(getattr(msg, f"chan{ch}_raw"))
                if ch <= 8 and v == UINT16_MAX or ch > 8 and v in (0, UINT16_MAX):
                    continue  # ignore: keep the channel as it is
                pwm[i] = PWM_NEUTRAL_US if v == 0 else normalized_to_pwm(pwm_to_normalized(v))
            self._pwm = pwm
        else:
            return
        self._t_cmd = t
        self.commands_received += 1
