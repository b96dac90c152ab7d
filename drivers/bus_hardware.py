"""A thruster / sensor bus driver as the control node's own hardware: the one-process vehicle.

With ``[driver] in_process = true`` the control node drives the bus itself instead of talking to a
driver node over Zenoh: no hop between a sensor frame and the tick that uses it, at the price of
the bus's parsing inside the tick. ``read`` takes what the driver decoded since the previous tick
(sorted into :class:`~rov_hil.runtime.inputs.Inputs`; the newest thruster status is held) and the
driver's new drops by reason; ``write`` sends the tick's command. The lifecycle is the driver's:
``deactivate`` sends its neutral command.
"""

from __future__ import annotations

from rov_hil.contract.messages import ThrusterCommand
from rov_hil.runtime.inputs import Inputs, add_payloads
from rov_hil.runtime.lifecycle import ACTIVE, Lifecycle, LifecycleError


class BusDriverHardware(Lifecycle):
    """The control node's hardware over a bus driver in its own process (module docstring).

    Parameters
    ----------
    driver : DroneCanDriver or MavlinkThrusterIO
        Built by :func:`drivers.factory.make_thruster_bus`, not yet configured.
    """

    def __init__(self, driver):
        self.driver = driver
        self._status = None  # newest ThrusterStatus (the driver reports ESC timeouts in it)
        self._drops_before: dict = {}

    def on_configure(self) -> None:
        self.driver.configure()

    def on_activate(self) -> None:
        self.driver.activate()

    def on_deactivate(self, t: float | None = None) -> None:
        self.driver.deactivate(t)

    def on_shutdown(self) -> None:
        self.driver.shutdown()

    def fileno(self) -> int | None:
        return getattr(self.driver, "fileno", lambda: None)()

    def read(self, t: float, dt: float) -> Inputs:
        """What the driver decoded since the previous read, and its new drops by reason."""
        inputs = add_payloads(Inputs(), self.driver.read(t))
        if inputs.thruster_status is not None:
            self._status = inputs.thruster_status
        inputs.thruster_status = self._status
        drops = dict(getattr(self.driver, "drops", {}))
        inputs.dropped = {r: n - self._drops_before.get(r, 0) for r, n in drops.items()
                          if n != self._drops_before.get(r, 0)}
        self._drops_before = drops
        return inputs

    def write(self, t: float, dt: float, command: ThrusterCommand) -> None:
        """Send the tick's command on the bus.

        Raises
        ------
        LifecycleError
            If the hardware is not active (a lifecycle error of the caller).
        """
        if self.state != ACTIVE:
            raise LifecycleError(f"BusDriverHardware.write() in state {self.state}")
        self.driver.write(t, command)
