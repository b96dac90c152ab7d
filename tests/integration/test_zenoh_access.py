"""Who may join the vehicle's hub and what each node may say there, with real Zenoh sessions on loopback.

The hub is a session opened from a node's settings with the access file of ``write_credentials``;
the nodes are its clients, each with its own credentials; a third session without valid
credentials stands for any other process on the vehicle computer.
"""

import os
import stat
import time

import numpy as np
import pytest

from polling import wait_until

from rov_hil.contract import keys
from rov_hil.contract.messages import PAYLOAD_TYPES, OperatorRequest, ThrusterCommand
from rov_hil.errors import ConfigError
from rov_hil.runtime.mailbox import Mailbox, simulator_channels
from rov_hil.runtime.zenoh_access import (
    LOOP_TEST_NODES,
    VEHICLE_NODES,
    check_node_identity,
    load_access,
    load_credentials,
    write_credentials,
)
from rov_hil.runtime.zenoh_session import (
    ContractPublisher,
    ZenohSessionError,
    ZenohSettings,
    free_loopback_port,
    open_session,
)

V = "rov1"


@pytest.fixture
def hub(tmp_path):
    """(credential files, port, hub session, what the hub heard as [(key, payload bytes)])."""
    files = write_credentials(tmp_path / "credentials", V, loop_test=True)
    port = free_loopback_port()
    heard = []
    with open_session(ZenohSettings.listener(port, access=str(files["access"]))) as session:
        session.declare_subscriber(keys.vehicle_all(V), lambda s: heard.append((str(s.key_expr),
                                                                                 s.payload.to_bytes())))
        yield files, port, session, heard


def test_credentials_are_private_fresh_and_never_replaced_by_accident(tmp_path):
    d = tmp_path / "c"
    files = write_credentials(d, V)
    assert sorted(files) == sorted(VEHICLE_NODES + ("access",))
    assert stat.S_IMODE(d.stat().st_mode) == 0o700
    for p in d.iterdir():
        assert stat.S_IMODE(p.stat().st_mode) == 0o600, p
    creds = {n: load_credentials(files[n]) for n in VEHICLE_NODES}
    assert {n: c.user for n, c in creds.items()} == {n: n for n in VEHICLE_NODES}
    assert len({c.password for c in creds.values()}) == len(VEHICLE_NODES)  # one password each
    assert "password" not in repr(creds["driver"]).replace("password=<hidden>", "")
    assert load_access(files["access"]).access_control["default_permission"] == "deny"
    with pytest.raises(ConfigError, match="--force"):
        write_credentials(d, V)
    again = write_credentials(d, V, force=True)
    assert load_credentials(again["control"]).password != creds["control"].password  # per deployment
    os.chmod(files["link"], 0o644)
    with pytest.raises(ConfigError, match="readable by others"):
        load_credentials(files["link"])
    with pytest.raises(ConfigError, match="does not exist"):
        load_credentials(d / "nobody.toml")
    assert "firmware_sim" in write_credentials(tmp_path / "loop", V, loop_test=True)  # loop tests only


@pytest.mark.parametrize("who", ["anonymous", "wrong password", "unknown user"])
def test_the_hub_refuses_a_session_without_valid_credentials(hub, tmp_path, who):
    files, port, _, heard = hub
    fake = tmp_path / "fake.toml"
    user = {"anonymous": None, "wrong password": "control", "unknown user": "mallory"}[who]
    if user is not None:
        fake.write_text(f'user = "{user}"\npassword = "{load_credentials(files["link"]).password}"\n')
        fake.chmod(0o600)
    with pytest.raises(ZenohSessionError, match="Unable to connect"):
        open_session(ZenohSettings.connector(port, connect_timeout_s=1.0,
                                             credentials=str(fake) if user else None))
    # as a peer it opens (it keeps retrying in the background) but never gets in
    with open_session(ZenohSettings(connect=(f"tcp/127.0.0.1:{port}",), credentials=str(fake) if user else None)) as s:
        for _ in range(20):
            s.put(keys.operator_request(V), OperatorRequest(kind=OperatorRequest.ARM).encode())
            s.put(keys.thrusters_cmd(V), ThrusterCommand(armed=1, normalized=np.ones(8)).encode())
            time.sleep(0.01)
        time.sleep(0.2)
        assert s.info.transports() == []
    assert heard == []


def heard_by_hub(session):
    """Wait until the hub's wildcard subscriber is known to this client (its puts then reach it)."""
    pub = session.declare_publisher(keys.sensor_imu(V))
    assert wait_until(lambda: pub.matching_status.matching)
    pub.undeclare()


def _every_key():
    return sorted({keys.key_for(tp, V) for tp in PAYLOAD_TYPES.values()})


@pytest.mark.parametrize("node", LOOP_TEST_NODES)
def test_each_node_puts_only_its_own_keys_and_its_own_liveliness_token(hub, node):
    files, port, hub_session, heard = hub
    alive = []
    hub_session.liveliness().declare_subscriber(keys.alive_all(V), lambda s: alive.append(str(s.key_expr)),
                                                history=True)
    with open_session(ZenohSettings.connector(port, credentials=str(files[node]))) as s:
        heard_by_hub(s)
        for key in _every_key():
            s.put(key, node.encode())
        tokens = [s.liveliness().declare_token(keys.alive(V, n)) for n in LOOP_TEST_NODES]
        allowed = {keys.key_for(tp, V) for tp in keys.NODE_PUBLISHES.get(node, ()) + keys.LOOP_TEST_PUBLISHES.get(node, ())}
        assert wait_until(lambda: len(heard) >= len(allowed) and alive)
        time.sleep(0.3)  # anything let through by mistake has arrived by now
        for t in tokens:
            t.undeclare()
    assert sorted(k for k, _ in heard) == sorted(allowed)
    assert set(alive) == {keys.alive(V, node)}


def test_thruster_commands_only_from_the_control_node_and_operator_requests_only_from_the_link(hub):
    """In a loop test the simulator's scripted operator may request too; on a vehicle it may not
    (next test)."""
    files, port, _, heard = hub
    expected = []
    for node in LOOP_TEST_NODES:
        if node == "control":
            continue
        with open_session(ZenohSettings.connector(port, credentials=str(files[node]))) as s:
            heard_by_hub(s)
            s.put(keys.thrusters_cmd(V), ThrusterCommand(armed=1, normalized=np.ones(8)).encode())
            s.put(keys.operator_request(V), OperatorRequest(kind=OperatorRequest.ARM).encode())
            if node in ("link", "firmware_sim"):
                expected.append(keys.operator_request(V))
                assert wait_until(lambda: len(heard) == len(expected))
            time.sleep(0.2)
    assert [k for k, _ in heard] == expected


def test_a_vehicle_hub_refuses_the_scripted_operator(tmp_path):
    """The vehicle's list (no loop test) knows no simulator, and the node the simulator stands in
    for there, the driver, may not put the operator keys: only the link node arms a vehicle."""
    files = write_credentials(tmp_path / "vehicle", V)
    loop = write_credentials(tmp_path / "loop", V, loop_test=True)
    port = free_loopback_port()
    heard = []
    operator_keys = [keys.operator_request(V), keys.operator_input(V), keys.operator_heartbeat(V)]
    with open_session(ZenohSettings.listener(port, access=str(files["access"]))) as hub_session:
        hub_session.declare_subscriber(keys.vehicle_all(V), lambda s: heard.append(str(s.key_expr)))
        with pytest.raises(ZenohSessionError, match="Unable to connect"):
            open_session(ZenohSettings.connector(port, connect_timeout_s=1.0, credentials=str(loop["firmware_sim"])))
        with open_session(ZenohSettings.connector(port, credentials=str(files["driver"]))) as s:
            heard_by_hub(s)
            for key in operator_keys:
                s.put(key, OperatorRequest(kind=OperatorRequest.ARM).encode())
            s.put(keys.sensor_imu(V), b"x")  # its own key gets through: the puts above were heard and refused
            assert wait_until(lambda: heard)
            time.sleep(0.2)
        with open_session(ZenohSettings.connector(port, credentials=str(files["link"]))) as s:
            heard_by_hub(s)
            s.put(keys.operator_request(V), OperatorRequest(kind=OperatorRequest.ARM).encode())
            assert wait_until(lambda: len(heard) == 2)
    assert heard == [keys.sensor_imu(V), keys.operator_request(V)]


def test_a_forged_publisher_cannot_block_the_genuine_stream_by_a_sequence_jump(hub):
    """The measured defect: a second publisher on the command key jumped ``seq`` ahead and the
    genuine commands behind it were dropped as out of order (1436 of them). Sequence numbers are now
    followed per publishing session. Here the second publisher has the control node's credentials
    (a restarted control node; a forger would be refused by the hub before it got here)."""
    files, port, hub_session, _ = hub
    with open_session(ZenohSettings.connector(port, credentials=str(files["driver"]))) as driver, \
            Mailbox(simulator_channels(V, depth=4096)) as box, \
            open_session(ZenohSettings.connector(port, credentials=str(files["control"]))) as other:
        box.subscribe(driver)
        genuine = ContractPublisher(hub_session, keys.thrusters_cmd(V), ThrusterCommand)
        forged = ContractPublisher(other, keys.thrusters_cmd(V), ThrusterCommand)
        assert genuine.wait_matched(5.0) and forged.wait_matched(5.0)
        cmd = ThrusterCommand(armed=0, normalized=np.zeros(8))
        for k in range(200):
            genuine.put(cmd, t_publish=0.01 * k, seq=k)
            if k == 50:  # far ahead of the genuine stream, and later in time
                forged.put(cmd, t_publish=100.0, seq=k + 1_000_000)
            time.sleep(0.0005)
        assert wait_until(lambda: box.accepted["command"] == 201), (box.accepted, box.dropped())
    assert box.dropped() == {}
    got = box.take_channel("command")
    assert sorted(p.seq for p in got if p.seq < 1_000_000) == list(range(200))


def test_a_node_process_joins_only_authenticated_under_its_own_name(hub, tmp_path):
    files, port, _, _ = hub
    spoke = ZenohSettings.connector(port, credentials=str(files["driver"]))
    check_node_identity(spoke, "driver", "driver.toml")
    with pytest.raises(ConfigError, match="not this node 'link'"):
        check_node_identity(spoke, "link", "link.toml")
    with pytest.raises(ConfigError, match=r"\[zenoh\] credentials is needed"):
        check_node_identity(ZenohSettings.connector(port), "driver", "driver.toml")
    with pytest.raises(ConfigError, match="without \\[zenoh\\] access"):
        check_node_identity(ZenohSettings.listener(port, credentials=str(files["control"])), "control", "c.toml")
    with pytest.raises(ConfigError, match="without \\[zenoh\\] access"):
        check_node_identity(ZenohSettings(), "control", "c.toml")  # an ephemeral listener is a door too
    check_node_identity(ZenohSettings.listener(port, access=str(files["access"])), "control", "c.toml")
    with pytest.raises(ConfigError, match="presents no credentials"):
        ZenohSettings.listener(port, credentials=str(files["control"]), access=str(files["access"]))
    with pytest.raises(ConfigError, match="client listens on nothing"):
        ZenohSettings.connector(port, access=str(files["access"]))


def test_the_credentials_command_and_the_derived_client_settings(tmp_path, capsys):
    from rov_hil.runtime.node_config import load_driver_config, load_link_config
    from rov_hil_app.cli import main

    d = tmp_path / "creds"
    assert main(["credentials", "--out", str(d), "--vehicle-id", "rov7"]) == 0
    assert "mode 0600" in capsys.readouterr().out
    assert load_access(d / "access.json").vehicle_id == "rov7"
    assert main(["credentials", "--out", str(d)]) == 2  # never replaced by accident
    assert "--force" in capsys.readouterr().err
    p = tmp_path / "vehicle.toml"
    p.write_text(f'[zenoh]\nlisten = ["tcp/127.0.0.1:7555"]\naccess = "{d / "access.json"}"\n[control]\noperator = '
                 '"default"\n[bus]\nconfig = "vehicle_socketcan"\n')
    for cfg, name in ((load_driver_config(p), "driver"), (load_link_config(p), "link")):
        assert cfg.zenoh.mode == "client" and cfg.zenoh.connect == ("tcp/127.0.0.1:7555",) and not cfg.zenoh.listens
        assert cfg.zenoh.credentials == str(d / f"{name}.toml")
        check_node_identity(cfg.zenoh, name, str(p))  # its own user, beside the hub's access file
