"""A simulated depth (pressure) sensor node: depth → ``uavcan.equipment.air_data.StaticPressure``.

p = p_surface + ρ g z (z depth, positive down). The constants must match the driver's
``[bus.can.depth]`` settings, as a real sensor's calibration must match the vehicle's.
"""

from __future__ import annotations

from dataclasses import dataclass

from drivers.can import can_id as canid
from drivers.can import codec
from firmware_sim.devices.dronecan_node import Frame, SimNode


@dataclass
class SimPressureNode(SimNode):
    """The depth sensor's node."""

    surface_pressure_pa: float = 101_325.0  # [Pa]
    water_density_kg_m3: float = 1000.0  # [kg/m³]
    gravity_m_s2: float = 9.81  # [m/s²]
    variance_pa2: float = 4.0  # [Pa²] reported variance
    samples: int = 0

    def sample(self, t: float, depth: float) -> list[Frame]:
        """Frames of one pressure reading at ``depth`` [m] taken at ``t`` [s]."""
        self.samples += 1
        p = self.surface_pressure_pa + self.water_density_kg_m3 * self.gravity_m_s2 * float(depth)
        return self.emit(codec.StaticPressure(static_pressure=p, static_pressure_variance=self.variance_pa2),
                         canid.PRIORITY_MEDIUM)
