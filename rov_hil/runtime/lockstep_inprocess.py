"""The in-process lockstep loop: simulated time advances only after the core answered the tick.

Deterministic and as fast as the machine allows — the way ArduPilot SITL and PX4 lockstep run,
with both sides in one process (the cross-process handshake is :mod:`rov_hil.runtime.lockstep`).
The loop is the three calls of ros2_control: ``read(t, dt)``, ``update(t, dt)``, ``write(t, dt)``.
"""

from __future__ import annotations

from typing import Callable


def run_lockstep(core, hardware, rate_hz: float, duration: float,
                 on_tick: Callable | None = None, arm: bool = True) -> int:
    """Run ticks k = 0..N with t = k/rate for ``duration`` seconds; returns the number of ticks.

    ``on_tick(k, t, inputs, output)`` is called after each update (recorders, fault schedules).
    """
    dt = 1.0 / rate_hz
    n = int(round(duration * rate_hz))
    hardware.configure()
    hardware.activate()
    if arm:
        core.arm()
    try:
        for k in range(n + 1):
            t = k * dt
            inputs = hardware.read(t, dt)
            out = core.update(t, dt, inputs)
            if on_tick is not None:
                on_tick(k, t, inputs, out)
            hardware.write(t, dt, out.command)
    finally:
        core.disarm()
        hardware.deactivate()
        hardware.shutdown()
    return n + 1
