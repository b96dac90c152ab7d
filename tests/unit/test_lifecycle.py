"""The one lifecycle of the nodes and bus drivers (rov_hil.runtime.lifecycle)."""

import pytest

from drivers.can.driver import DroneCanDriver
from drivers.mavlink.link_node import LinkNode
from drivers.mavlink.thruster_io import MavlinkThrusterIO
from drivers.node import DriverNode
from firmware_sim.node import SimulatorNode
from rov_hil.runtime.lifecycle import ACTIVE, FINALIZED, INACTIVE, UNCONFIGURED, Lifecycle, LifecycleError
from rov_hil.runtime.node import ControlNode


class Probe(Lifecycle):
    def __init__(self):
        self.calls = []

    def on_configure(self):
        self.calls.append("configure")

    def on_activate(self):
        self.calls.append("activate")

    def on_deactivate(self, t=None):
        self.calls.append(("deactivate", t))

    def on_shutdown(self):
        self.calls.append("shutdown")


def test_transitions_in_order_repeats_are_no_ops_and_shutdown_deactivates_first():
    p = Probe()
    assert p.state == UNCONFIGURED
    with pytest.raises(LifecycleError, match="activate"):
        p.activate()  # out of order
    p.configure()
    p.configure()
    assert p.state == INACTIVE
    p.activate()
    p.activate()
    assert p.state == ACTIVE
    p.deactivate(2.5)
    p.deactivate(3.0)  # not active any more: nothing
    p.activate()
    p.shutdown()
    p.shutdown()
    assert p.state == FINALIZED
    assert p.calls == ["configure", "activate", ("deactivate", 2.5), "activate", ("deactivate", None), "shutdown"]
    with pytest.raises(LifecycleError, match="configure"):
        p.configure()  # a finalized object stays finalized


def test_a_failed_configure_leaves_it_unconfigured():
    class Broken(Probe):
        def on_configure(self):
            raise OSError("no such device")

    b = Broken()
    with pytest.raises(OSError):
        b.configure()
    assert b.state == UNCONFIGURED
    b.shutdown()  # still closes what it may hold
    assert b.state == FINALIZED and b.calls == ["shutdown"]


@pytest.mark.parametrize("cls", [ControlNode, DriverNode, LinkNode, SimulatorNode, DroneCanDriver, MavlinkThrusterIO])
def test_every_node_and_bus_driver_has_this_lifecycle(cls):
    assert issubclass(cls, Lifecycle)
    for name in ("configure", "activate", "deactivate", "shutdown"):
        assert getattr(cls, name) is getattr(Lifecycle, name)  # defined once, not overridden
