"""Hardware drivers: real protocols ↔ the payload contract of :mod:`rov_hil.contract`.

Every thruster bus driver has the same lifecycle (shaped like a ros2_control hardware interface) and
takes time as an argument; none of its loop methods blocks on I/O::

    from drivers.factory import load_bus_config, make_thruster_bus

    driver = make_thruster_bus(load_bus_config("sim_slcan_pty"))   # [bus] kind = "can" | "mavlink"
    driver.configure()                 # open the bus (may take the adapter's open time)
    driver.activate()                  # from now on write() transmits
    payloads = driver.read(t)          # contract payloads received since the last read
    driver.write(t, command)           # ThrusterCommand -> bus traffic (disarmed -> neutral)
    driver.deactivate()                # one neutral command, then silence
    driver.shutdown()                  # close the bus

Failure handling is one policy (:mod:`drivers.failures`): anything malformed or undeliverable is
dropped and counted by reason in ``driver.drops``; ``read``/``write`` never raise. Only
``configure`` raises, with :class:`~drivers.failures.BusUnavailable`, when the bus cannot be opened.

Packages: :mod:`drivers.can` (DroneCAN ESCs and sensors), :mod:`drivers.mavlink` (thruster I/O board,
operator link). Import from the modules (``drivers.factory``, ``drivers.failures``); this package
re-exports them for convenience.
"""

from drivers.factory import BACKENDS, load_bus_config, make_thruster_bus
from drivers.failures import BusUnavailable, DropCounter

__all__ = ["BACKENDS", "BusUnavailable", "DropCounter", "make_thruster_bus", "load_bus_config"]
