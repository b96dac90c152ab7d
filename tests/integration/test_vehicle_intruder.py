"""A third Zenoh session on the vehicle computer, against the vehicle's own processes.

``rov-hil sil --realtime --bus can`` runs the control node (the hub), the driver node and the
simulated DroneCAN devices, each authenticated with the run's throwaway credentials. An intruder
process on the same host — here real Zenoh sessions without credentials or with a wrong password,
and one with the link node's valid credentials — tries what was measured before the hub checked
who connects and who publishes what: arm the vehicle on ``operator/request`` (it armed), push
random right-size ``ThrusterCommand`` bodies and forged well-formed commands (the thrusters produced
up to 21 N and 16.7 N on a disarmed vehicle), and jump the command ``seq`` ahead (1436 genuine
commands were dropped as out of order).
"""

import json
import time

import numpy as np
import pytest

from mavlink_gcs import HOST, free_udp_port
from rov_hil.config import parse_toml
from rov_hil.contract import keys
from rov_hil.contract.messages import OperatorRequest, ThrusterCommand
from rov_hil.runtime.recorder import read_log
from rov_hil.runtime.timeseries import read_csv
from rov_hil.runtime.zenoh_session import ZenohSessionError, ZenohSettings, open_session
from rov_hil_app.jobs.sil import SilOptions

V = "rov1"
ATTACK_S = 3.0  # [s] how long the intruder tries


def hub_endpoint(run) -> str:
    cfg = parse_toml(str(run.paths.control_config), run.paths.control_config.read_text())
    return cfg["zenoh"]["listen"][0]


def fake_credentials(tmp_path, user: str, password: str):
    p = tmp_path / f"{user}-fake.toml"
    p.write_text(f'user = "{user}"\npassword = "{password}"\n')
    p.chmod(0o600)
    return str(p)


def attack(sessions, seconds: float, seed: int = 1) -> int:
    """Every 2 ms from each session: an arm request, a mode change, a forged full-thrust command with a
    seq far ahead, and a random right-size command body. Returns the rounds sent."""
    rng = np.random.default_rng(seed)
    size = ThrusterCommand.size()
    forged = ThrusterCommand(armed=1, normalized=np.full(8, 0.8), force=np.full(8, 16.7))
    arm = OperatorRequest(kind=OperatorRequest.ARM, source=255).encode()
    mode = OperatorRequest(kind=OperatorRequest.SET_MODE, mode=19, source=255).encode()
    end = time.monotonic() + seconds
    rounds = 0
    while time.monotonic() < end:
        for s in sessions:
            s.put(keys.operator_request(V), arm)
            s.put(keys.operator_request(V), mode)
            cmd = ThrusterCommand(seq=(2**31 + rounds) & 0xFFFFFFFF, t_sample=1e6, t_publish=1e6, armed=1,
                                  normalized=forged.normalized, force=forged.force)
            s.put(keys.thrusters_cmd(V), cmd.encode())
            body = bytearray(rng.integers(0, 256, size, dtype=np.uint8).tobytes())
            body[:2] = cmd.encode()[:2]  # the right version and type: only the body is random
            s.put(keys.thrusters_cmd(V), bytes(body))
        rounds += 1
        time.sleep(0.002)
    return rounds


def intruders(ep: str, tmp_path, password: str):
    """The sessions an intruder gets: as clients the hub refuses them at once; as peers they open
    (and keep retrying in the background) but never get in."""
    creds = [None, fake_credentials(tmp_path, "control", password), fake_credentials(tmp_path, "link", "guess")]
    for c in creds:
        with pytest.raises(ZenohSessionError, match="Unable to connect"):
            open_session(ZenohSettings(mode="client", listen=(), connect=(ep,), connect_timeout_s=1.0, credentials=c))
    return [open_session(ZenohSettings(connect=(ep,), credentials=c)) for c in creds]


def test_an_intruder_can_neither_arm_nor_move_a_thruster(sil_run, tmp_path):
    """The vehicle waits disarmed for a ground station (the operator's mode machine in the loop)."""
    opts = SilOptions(scenario="station-keeping", duration=30.0, realtime=True, bus="can",
                      gcs=f"udpin:{HOST}:{free_udp_port()}")
    run = sil_run(opts)
    sessions = intruders(hub_endpoint(run), tmp_path, password="0" * 48)
    try:
        run.sleep_until(1.0)
        assert attack(sessions, ATTACK_S) > 100
        for s in sessions:
            assert s.info.transports() == []  # never connected
    finally:
        for s in sessions:
            s.close()
    time.sleep(0.5)
    run.reap()
    assert run.returncodes == {"link": 0, "control": 0, "firmware_sim": 0, "driver": 0}
    log = read_log(run.paths.flight_log)
    t = log.column("/control/status", "t_sample")
    assert t.size and t[-1] > 1.0 + ATTACK_S
    assert not log.column("/control/status", "armed").any()  # never armed
    assert not log.column("/actuator/thrusters/cmd", "armed").any()
    tr = read_csv(run.paths.sim_trace)
    outs = np.column_stack([tr[f"out{i}"] for i in range(1, 9)])
    thrust = np.column_stack([tr[f"thrust{i}"] for i in range(1, 9)])
    assert tr["t"][-1] > 1.0 + ATTACK_S
    assert not outs.any() and np.abs(thrust).max() == 0.0  # no thruster moved, not even a little
    drv = json.loads(run.paths.driver_summary.read_text())["report"]
    assert drv["dropped_commands"] == {}  # nothing foreign reached the driver's mailbox either


def test_an_intruder_cannot_block_the_genuine_commands(sil_run, tmp_path):
    """Armed and flying: the intruder's seq jumps, and the link node's own credentials used to put
    thruster commands (its user may put operator keys only), never reach the driver; every command
    of the control node is received, none dropped as out of order."""
    opts = SilOptions(scenario="station-keeping", duration=3.0 + ATTACK_S, realtime=True, bus="can")
    run = sil_run(opts)
    ep = hub_endpoint(run)
    sessions = intruders(ep, tmp_path, password="f" * 48)
    link = open_session(ZenohSettings.connector(int(ep.rsplit(":", 1)[1]),
                                                credentials=str(run.paths.credentials / "link.toml")))
    try:
        run.sleep_until(1.0)
        assert attack(sessions + [link], ATTACK_S) > 100
    finally:
        for s in sessions + [link]:
            s.close()
    codes = run.wait()
    run.reap()
    assert codes == {"control": 0, "firmware_sim": 0, "driver": 0}
    drv = json.loads(run.paths.driver_summary.read_text())["report"]
    log = read_log(run.paths.flight_log)
    sent = log.column("/actuator/thrusters/cmd", "t_sample").size
    assert drv["dropped_commands"] == {}
    # every command of the control node arrived but what a loaded host's Zenoh queue dropped (real-time keys
    # drop rather than block the loop; measured under load: 16 of 1201), and none was dropped as out of order
    assert drv["commands_received"] >= 0.95 * sent
    armed = log.column("/control/status", "armed")
    assert np.mean(armed[log.column("/control/status", "t_sample") > 0.5] == 1) > 0.99
    tr = read_csv(run.paths.sim_trace)
    outs = np.column_stack([tr[f"out{i}"] for i in range(1, 9)])
    assert np.abs(outs).max() < 0.8  # the forged 0.8 never reached an ESC
