"""The driver node's part of the vehicle's runtime file, and the simulator's bus keys."""

import pytest

from rov_hil.config import config_root
from rov_hil.errors import ConfigError
from rov_hil.runtime.node_config import load_control_config, load_driver_config, load_simulator_config

VEHICLE = config_root() / "runtime" / "vehicle_rov1.toml"


def test_the_vehicle_file_names_its_bus_and_its_driver_node():
    d = load_driver_config(VEHICLE)
    assert d.bus["kind"] == "can" and d.bus["can"]["interface"] == "socketcan"
    assert d.bus_label.endswith("vehicle_socketcan.toml")
    assert d.node.name == "driver" and d.control_node == "control" and d.node.vehicle_id == "rov1"
    assert d.zenoh.connect == ("tcp/127.0.0.1:7448",) and d.runtime.process_fifo_priority == 52
    assert load_control_config(VEHICLE).thruster_node == "driver"  # the control node watches it


def write(tmp_path, text):
    p = tmp_path / "node.toml"
    p.write_text(text)
    return p


def test_inline_bus_and_derived_connection(tmp_path):
    p = write(tmp_path, '[zenoh]\nlisten = ["tcp/127.0.0.1:7555"]\n[bus]\nkind = "mavlink"\n[bus.mavlink]\n'
                        'url = "udpout:127.0.0.1:14660"\n[driver]\nname = "io"\ncommand_timeout_s = 0.05\n')
    d = load_driver_config(p)
    assert d.bus["kind"] == "mavlink" and d.node.name == "io" and d.command_timeout_s == 0.05
    assert d.zenoh.connect == ("tcp/127.0.0.1:7555",)  # the control node's listener
    assert load_control_config(p).thruster_node == "io"


@pytest.mark.parametrize("text, words", [
    ('[bus]\nconfig = "vehicle_socketcan"\nkind = "can"\n', "no other key"),
    ('[bus]\nchannel = "can0"\n', "needs config"),
    ('[bus]\nconfig = "vehicle_socketcan"\n', "[driver.zenoh] is needed"),
    ('[zenoh]\nlisten = ["tcp/127.0.0.1:7555"]\n[bus]\nconfig = "vehicle_socketcan"\n[driver]\ncommand_timeout_s = 0\n',
     "command_timeout_s"),
    ('[zenoh]\nlisten = ["tcp/127.0.0.1:7555"]\n[bus]\nconfig = "vehicle_socketcan"\n[driver]\ntimeout = 1\n',
     "unknown key"),
    ('[zenoh]\nlisten = ["tcp/127.0.0.1:7555"]\n[bus]\nconfig = "no_such_bus"\n', "no_such_bus"),
])
def test_bad_driver_configs_are_named(tmp_path, text, words):
    with pytest.raises(ConfigError, match=words.replace("[", r"\[").replace("]", r"\]")):
        load_driver_config(write(tmp_path, text))


@pytest.mark.parametrize("text, words", [
    ('[sim]\nbus = "can"\n[clock]\nmode = "wall"\n', "bus_link"),
    ('[sim]\nbus = "mavlink"\n[clock]\nmode = "wall"\n', "bus_port"),
    ('[sim]\nbus = "spi"\n[clock]\nmode = "wall"\n', "must be one of"),
    ('[sim.faults]\npower_off = [[2, 4.0]]\n', "need sim.bus"),
    ('[sim]\nbus = "can"\nbus_link = "x"\n[sim.faults]\npower_off = [[8, 4.0]]\n', "index 0..7"),
    ('[sim]\nbus = "can"\nbus_link = "x"\n[sim.faults]\npower_off = [[1, -1.0]]\n', "t_s"),
    ('[sim]\nbus = "can"\nbus_link = "x"\n[sim.faults]\npower_off = [2, 4.0]\n', "entries"),
    ('[sim]\nbus = "can"\nbus_link = "x"\n[sim.faults]\nfuzz_frames = -3\n', "fuzz_frames"),
    ('[sim]\nbus = "can"\nbus_link = "x"\n[sim.faults]\nfuzz_per_tick = 0\n', "fuzz_per_tick"),
    ('[sim]\nbus = "can"\nbus_link = "x"\n[sim.faults]\nfuz_frames = 3\n', "unknown key"),
    ('[sim]\nbus = "mavlink"\nbus_port = 14700\n[sim.faults]\nfuzz_frames = 3\n', "CAN frames"),
    ('[sim]\nbus = "can"\nbus_link = "x"\n[sim.faults]\nfuzz_seed = 1.5\n', "fuzz_seed: expected an integer"),
    ('[sim]\nseed = -1\n', "sim.seed: -1 must be in 0.."),
    ('[sim]\nseed = true\n', "sim.seed: expected an integer"),
])
def test_bad_simulator_bus_keys_are_named(tmp_path, text, words):
    with pytest.raises(ConfigError, match=words):
        load_simulator_config(write(tmp_path, text))


def test_simulator_on_a_bus(tmp_path):
    c = load_simulator_config(write(tmp_path, '[sim]\nbus = "mavlink"\nbus_port = 14700\n[clock]\nmode = "wall"\n'))
    assert c.bus == "mavlink" and c.bus_port == 14700 and c.faults["power_off"] == ()


def test_simulator_bus_faults_in_lockstep(tmp_path):
    c = load_simulator_config(write(tmp_path, '[sim]\nbus = "can"\nbus_link = "x"\n[sim.faults]\n'
                                              'power_off = [[2, 4.0], [0, 1]]\nfuzz_frames = 100\nfuzz_seed = 3\n'))
    assert c.clock.lockstep
    assert c.faults == {"power_off": ((4.0, 2), (1.0, 0)), "fuzz_frames": 100, "fuzz_per_tick": 20, "fuzz_seed": 3,
                        "fuzz_start_s": 1.0}


def test_the_driver_follows_the_file_clock(tmp_path):
    base = '[zenoh]\nlisten = ["tcp/127.0.0.1:7555"]\n[bus]\nconfig = "vehicle_socketcan"\n'
    wall = load_driver_config(write(tmp_path, base + '[clock]\nmode = "wall"\n'))
    assert not wall.lockstep and wall.rate_hz is None
    lock = load_driver_config(write(tmp_path, base + '[control]\nrate_hz = 250.0\n[clock]\nmode = "lockstep"\n'))
    assert lock.lockstep and lock.rate_hz == 250.0
    assert not load_driver_config(VEHICLE).lockstep  # the vehicle runs on the wall clock


def test_the_vehicle_file_names_its_operator_link_node():
    from rov_hil.runtime.node_config import load_link_config

    k = load_link_config(VEHICLE)
    assert k.node.name == "link" and k.control_node == "control" and k.operator == "default" and k.url == ""
    assert k.zenoh.connect == ("tcp/127.0.0.1:7448",) and k.poll_period_s == 0.01


@pytest.mark.parametrize("text, words", [
    ('[zenoh]\nlisten = ["tcp/127.0.0.1:7555"]\n[link]\nname = "l"\n', "needs control.operator"),
    ('[zenoh]\nlisten = ["tcp/127.0.0.1:7555"]\n[control]\noperator = "default"\n[link]\nurl2 = "x"\n', "unknown key"),
    ('[zenoh]\nlisten = ["tcp/127.0.0.1:7555"]\n[control]\noperator = "default"\n[link]\npoll_period_s = 0\n',
     "poll_period_s"),
    ('[control]\noperator = "default"\n[link]\nname = "l"\n', r"\[link.zenoh\] is needed"),
    ('[zenoh]\nlisten = ["tcp/127.0.0.1:7555"]\n[control]\noperator = "default"\n[link]\nname = "a/b"\n', "key segment"),
])
def test_bad_link_configs_are_named(tmp_path, text, words):
    from rov_hil.runtime.node_config import load_link_config

    with pytest.raises(ConfigError, match=words):
        load_link_config(write(tmp_path, text))


def test_in_process_bus_is_the_control_nodes_and_no_driver_node_runs(tmp_path):
    p = write(tmp_path, '[zenoh]\nlisten = ["tcp/127.0.0.1:7555"]\n[bus]\nconfig = "vehicle_socketcan"\n'
                        '[driver]\nin_process = true\n')
    c = load_control_config(p)
    assert c.bus["kind"] == "can" and c.thruster_node == ""  # nothing to watch: the bus is in this process
    with pytest.raises(ConfigError, match="drives this bus itself"):
        load_driver_config(p)
    assert load_control_config(VEHICLE).bus is None  # the vehicle's file runs a driver node
