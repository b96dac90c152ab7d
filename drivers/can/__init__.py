"""DroneCAN (UAVCAN v0) on python-can: the ESC, arm-encoder, IMU and depth-sensor bus.

Modules, protocol first:

- :mod:`~drivers.can.can_id`, :mod:`~drivers.can.crc`, :mod:`~drivers.can.bits`: identifier layout,
  transfer CRC, bit-level serialization.
- :mod:`~drivers.can.codec`: the messages (hand codec, byte-identical to ``dronecan``);
  :mod:`~drivers.can.reference`: ``dronecan`` itself with the vendor DSDL of ``dsdl/``.
- :mod:`~drivers.can.transfer`: segmentation and checked reassembly of multi-frame transfers.
- :mod:`~drivers.can.esc_health`: ESC liveness from Status and NodeStatus.
- :mod:`~drivers.can.driver`: :class:`~drivers.can.driver.DroneCanDriver`, the lifecycle driver.
- :mod:`~drivers.can.candump`: candump ``.log`` writer (``--can-log``) and reader.
- :mod:`~drivers.can.wire`: bit-exact frame length on the wire, for bus-load figures.
- :mod:`~drivers.can.slcan_bulk`: ``interface = "slcan_bulk"``, python-can's slcan with bulk,
  non-blocking serial I/O (15× less CPU per frame, never waits on a full port).

Arm joint angles travel as the vendor message ``rovhil.ArmJointCounts`` (DTID 20640, raw 14-bit counts,
``dsdl/rovhil``) rather than the standard ``actuator.Status`` (1011): its float16 position resolves
1.95 mrad near ±π against the encoder's 0.38 mrad, and it takes one 2-frame transfer per joint (12
frames per arm sample against 3). Through the arm's forward kinematics on the paper's paths
(``bench/bench_can.py``) rounding the counts to float16 raises the vehicle pose error from 1.04 to
1.40 mm rms (2.36 to 2.73 mm max) and the attitude error from 0.38 to 1.26 mrad max.
"""

from drivers.can.config import CanBusConfig
from drivers.can.driver import DroneCanDriver

__all__ = ["CanBusConfig", "DroneCanDriver"]
