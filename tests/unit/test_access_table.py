"""The access list is made from one table (``keys.NODE_PUBLISHES``): it must name what each node really publishes."""

import pytest

from rov_hil.contract import keys
from rov_hil.contract.messages import ControlStatus, Estimate, SimClock, ThrusterCommand
from rov_hil.runtime.zenoh_access import access_control
from rov_hil.runtime.zenoh_hardware import SimulatorLink


def test_the_table_is_what_the_nodes_publish():
    from drivers.mavlink import link_node
    from drivers import node as driver_node
    from rov_hil.runtime.zenoh_hardware import FOR_LINK, SimulatorLink

    assert set(keys.NODE_PUBLISHES["control"]) == {ThrusterCommand, Estimate, ControlStatus, *FOR_LINK}
    assert set(keys.NODE_PUBLISHES["driver"]) == set(driver_node.PUBLISHED)
    assert set(keys.LOOP_TEST_PUBLISHES["driver"]) == {SimClock}  # the lockstep clock of a simulated bus
    assert set(keys.NODE_PUBLISHES["link"]) == set(link_node.PUBLISHED)
    assert set(keys.LOOP_TEST_PUBLISHES["firmware_sim"]) == set(SimulatorLink.PUBLISHED + SimulatorLink.OPERATOR)


def test_thruster_commands_only_from_control_and_sim_keys_only_in_loop_tests():
    def puts(acl):
        rules = {r["id"]: r for r in acl["rules"]}
        return {p["id"]: {k for rid in p["rules"] for k in rules[rid]["key_exprs"]
                          if rules[rid]["flows"] == ["ingress"] and "put" in rules[rid]["messages"]}
                for p in acl["policies"]}

    vehicle, loop = puts(access_control("rov1")), puts(access_control("rov1", ("control", "driver", "link",
                                                                               "firmware_sim"), loop_test=True))
    cmd = keys.thrusters_cmd("rov1")
    assert [n for n, k in vehicle.items() if cmd in k] == ["control"] == [n for n, k in loop.items() if cmd in k]
    assert not any("/sim/" in k for ks in vehicle.values() for k in ks)
    assert keys.sim_clock("rov1") in loop["driver"] and keys.sim_truth("rov1") in loop["firmware_sim"]
    assert access_control("rov1")["default_permission"] == "deny"
    with pytest.raises(ValueError, match="firmware_sim"):
        access_control("rov1", ("firmware_sim",))  # the simulator publishes nothing outside loop tests


def test_the_scripted_operator_puts_the_operator_keys_only_in_loop_tests():
    from firmware_sim import operator_script

    def puts(acl):
        rules = {r["id"]: r for r in acl["rules"]}
        return {p["id"]: {k for rid in p["rules"] for k in rules[rid]["key_exprs"]
                          if rules[rid]["flows"] == ["ingress"] and "put" in rules[rid]["messages"]}
                for p in acl["policies"]}

    assert set(operator_script.PUBLISHED) == set(SimulatorLink.OPERATOR)
    ops = {keys.key_for(tp, "rov1") for tp in operator_script.PUBLISHED}
    vehicle = puts(access_control("rov1"))
    loop = puts(access_control("rov1", ("control", "driver", "link", "firmware_sim"), loop_test=True))
    assert [n for n, k in vehicle.items() if ops & k] == ["link"] and ops <= vehicle["link"]
    assert sorted(n for n, k in loop.items() if ops & k) == ["firmware_sim", "link"] and ops <= loop["firmware_sim"]
