"""Simulated buses: the device firmware of :mod:`firmware_sim.devices` behind a real driver interface.

- :class:`~firmware_sim.bus.can_vehicle.SimulatedCanVehicle` — the vehicle's DroneCAN side.
- :class:`~firmware_sim.bus.slcan_adapter.SlcanAdapter` — an emulated slcan USB-CAN adapter on a
  pseudo-terminal (:mod:`~firmware_sim.bus.pty_link`): cross-process, no kernel module.
- :class:`~firmware_sim.bus.python_can_adapter.PythonCanAdapter` — python-can ``virtual`` (one
  process) or socketcan ``vcan`` (where the kernel has it).
- :class:`~firmware_sim.bus.mavlink_endpoints.UdpEndpoint`,
  :class:`~firmware_sim.bus.mavlink_endpoints.PtySerialEndpoint` — the MAVLink I/O board's loopback
  UDP socket or emulated serial port.
"""
