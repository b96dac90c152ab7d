"""A simulated DroneCAN ESC: RawCommand in, normalized motor output and Status telemetry out.

Behaves as ESC firmware does (e.g. an AP_Periph ESC node):

- takes ``cmd[esc_index]`` of every ``esc.RawCommand`` (int14, −8192..8191; a shorter array leaves it
  unchanged);
- drives ``output = cmd / 8191`` (−1..1) until no command has arrived for ``command_timeout_s``, then
  stops (output 0) until the next command;
- publishes ``esc.Status`` at ``status_rate_hz`` and ``NodeStatus`` every second.

The truth plant reads :meth:`SimEsc.output` (normalized, the plant's thruster map turns it into
thrust) and may feed back measured rpm / current with :meth:`SimEsc.set_feedback`; without feedback
the Status reports ``rpm = output · rpm_max`` and zero current. ``powered`` / ``silent`` (from
:class:`~firmware_sim.devices.dronecan_node.SimNode`) are the fault hooks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from drivers.can import can_id as canid
from drivers.can import codec
from firmware_sim.devices.dronecan_node import Frame, SimNode
from rov_hil.allocation.thruster_map import INT14_MAX


@dataclass
class SimEsc(SimNode):
    """One ESC node (see the module docstring)."""

    esc_index: int = 0
    status_rate_hz: float = 25.0  # [Hz] esc.Status rate
    command_timeout_s: float = 0.2  # [s] output stops when the last command is older
    rpm_max: float = 3533.0  # [rev/min] at full command, for the default rpm telemetry
    voltage_v: float = 16.0  # [V] supply voltage reported
    temperature_k: float = 300.0  # [K] temperature reported
    commands: int = 0  # RawCommand transfers taken
    _cmd: int = field(default=0, repr=False)
    _t_cmd: float = field(default=-math.inf, repr=False)
    _t_status: float = field(default=-math.inf, repr=False)
    _rpm: float | None = field(default=None, repr=False)
    _current: float = field(default=0.0, repr=False)

    def on_message(self, t: float, source: int, msg: codec.Message) -> None:
        if not self.powered or not isinstance(msg, codec.RawCommand):
            return
        if self.esc_index < len(msg.cmd):
            self._cmd = msg.cmd[self.esc_index]
            self._t_cmd = t
            self.commands += 1

    def command_fresh(self, t: float) -> bool:
        """A command arrived within the timeout."""
        return t - self._t_cmd <= self.command_timeout_s

    def output(self, t: float) -> float:
        """Normalized motor output −1..1 at time ``t`` (0 when off or timed out)."""
        if not self.powered or not self.command_fresh(t):
            return 0.0
        return max(-INT14_MAX, min(INT14_MAX, self._cmd)) / INT14_MAX

    def set_feedback(self, rpm: float | None = None, current: float | None = None) -> None:
        """Measured values for the telemetry (from the plant); ``rpm=None`` restores the default."""
        self._rpm = rpm
        if current is not None:
            self._current = current

    def poll(self, t: float) -> list[Frame]:
        frames = self.heartbeat(t)
        if t - self._t_status >= 1.0 / self.status_rate_hz - 1e-9:  # tolerance: t is a float sum of steps
            self._t_status = t
            out = self.output(t)
            rpm = self._rpm if self._rpm is not None else out * self.rpm_max
            frames += self.emit(
                codec.EscStatus(error_count=0, voltage=self.voltage_v, current=self._current,
                                temperature=self.temperature_k, rpm=int(round(rpm)),
                                power_rating_pct=int(round(100 * abs(out))), esc_index=self.esc_index),
                canid.PRIORITY_MEDIUM,
            )
        return frames
