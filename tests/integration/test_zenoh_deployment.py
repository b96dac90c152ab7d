"""The multi-host example configs, run for real on loopback: mTLS to a router and both access-control lists.

``config/zenoh/{router,vehicle,topside}.json5`` are loaded as they are; only the router address
(moved to ``tls/127.0.0.1:<free port>``), the vehicle hub's port and the certificate paths (made
here with ``openssl``, as ``docs/deployment.md`` says) are replaced. A Python Zenoh session in
router mode stands in for ``zenohd``; the vehicle's hub is opened as the control node opens it, with
credentials and the access list of ``rov-hil credentials --uplink-cn router.rov-hil``. Multicast
scouting stays off everywhere.
"""

import json
import shutil
import subprocess
import time
from pathlib import Path

import pytest

from polling import wait_until
import zenoh

from rov_hil.runtime.zenoh_access import write_credentials
from rov_hil.runtime.zenoh_session import ZenohSessionError, ZenohSettings, free_loopback_port, open_session

CONFIGS = Path(__file__).resolve().parents[2] / "config" / "zenoh"
pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="openssl is needed to make certificates")


def make_certificates(d: Path) -> None:
    def run(*args):
        subprocess.run(["openssl", *args], cwd=d, check=True, capture_output=True, timeout=60)

    (d / "server.ext").write_text("basicConstraints=CA:FALSE\nkeyUsage=digitalSignature,keyEncipherment\n"
                                  "extendedKeyUsage=serverAuth\nsubjectAltName=IP:127.0.0.1\n")
    (d / "client.ext").write_text("basicConstraints=CA:FALSE\nkeyUsage=digitalSignature,keyEncipherment\n"
                                  "extendedKeyUsage=clientAuth\n")
    run("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "2", "-subj", "/CN=test CA",
        "-keyout", "ca-key.pem", "-out", "ca.pem")
    for name, cn, ext in (("router", "router.rov-hil", "server.ext"), ("vehicle", "rov1.vehicle.rov-hil", "client.ext"),
                          ("topside", "topside.rov-hil", "client.ext")):
        run("req", "-newkey", "rsa:2048", "-nodes", "-subj", f"/CN={cn}", "-keyout", f"{name}-key.pem",
            "-out", f"{name}.csr")
        run("x509", "-req", "-in", f"{name}.csr", "-CA", "ca.pem", "-CAkey", "ca-key.pem", "-CAcreateserial",
            "-days", "2", "-extfile", ext, "-out", f"{name}.pem")


def load(name: str, overrides: dict) -> zenoh.Config:
    cfg = zenoh.Config.from_file(str(CONFIGS / name))
    assert json.loads(cfg.get_json("scouting/multicast/enabled")) is False
    for key, value in overrides.items():
        cfg.insert_json5(key, json.dumps(value))
    return cfg


def test_router_acl_and_mtls_between_vehicle_and_topside(tmp_path):
    """The vehicle's hub (the control node: peer, users dictionary + access list on loopback, mTLS to
    the router) with a driver node as its client, topside as the router's client."""
    make_certificates(tmp_path)
    d = str(tmp_path)
    creds = write_credentials(tmp_path / "credentials", "rov1", uplink_cn="router.rov-hil")
    ep = f"tls/127.0.0.1:{free_loopback_port()}"
    hub_port = free_loopback_port()
    tls = "transport/link/tls/"
    router = load("router.json5", {"listen/endpoints": [ep], tls + "root_ca_certificate": f"{d}/ca.pem",
                                   tls + "listen_certificate": f"{d}/router.pem",
                                   tls + "listen_private_key": f"{d}/router-key.pem"})
    client = {tls + "root_ca_certificate": f"{d}/ca.pem", "connect/endpoints": [ep]}
    vehicle_file = tmp_path / "vehicle.json5"  # the packaged file with this test's paths and ports
    cfg = load("vehicle.json5", {**client, "listen/endpoints": [f"tcp/127.0.0.1:{hub_port}"],
                                 tls + "connect_certificate": f"{d}/vehicle.pem",
                                 tls + "connect_private_key": f"{d}/vehicle-key.pem"})
    vehicle_file.write_text(str(cfg))
    hub = ZenohSettings(config_file=str(vehicle_file), loopback_only=False, access=str(creds["access"]))
    topside = load("topside.json5", {**client, "connect/timeout_ms": 5000,
                                     tls + "connect_certificate": f"{d}/topside.pem",
                                     tls + "connect_private_key": f"{d}/topside-key.pem"})
    remote = zenoh.Locality.REMOTE  # count only what crossed a link, not a session's own puts
    with zenoh.open(router), open_session(hub) as v, zenoh.open(topside) as t, \
            open_session(ZenohSettings.connector(hub_port, credentials=str(creds["driver"]))) as drv:
        assert wait_until(lambda: list(v.info.routers_zid()) and list(t.info.routers_zid()))
        with pytest.raises(ZenohSessionError, match="Unable to connect"):  # no credentials: not on the vehicle
            open_session(ZenohSettings.connector(hub_port, connect_timeout_s=1.0))
        at_vehicle, at_topside, alive = [], [], []
        v.declare_subscriber("rov/rov1/**", lambda s: at_vehicle.append(str(s.key_expr)), allowed_origin=remote)
        t.declare_subscriber("rov/**", lambda s: at_topside.append(str(s.key_expr)), allowed_origin=remote)
        t.liveliness().declare_subscriber("rov/*/alive/**", lambda s: alive.append(str(s.key_expr)), history=True)
        token = v.liveliness().declare_token("rov/rov1/alive/control")
        assert wait_until(lambda: alive == ["rov/rov1/alive/control"])
        time.sleep(0.5)  # subscriber declarations have crossed the router
        for key in ("rov/rov1/operator/input", "rov/rov1/operator/request", "rov/rov1/setpoint",
                    "rov/rov1/actuator/thrusters/cmd", "rov/rov1/sim/clock", "rov/rov1/sensor/imu"):
            t.put(key, b"from topside")
        for key in ("rov/rov1/control/status", "rov/rov1/state/estimate", "rov/rov1/sim/truth",
                    "rov/rov1/actuator/thrusters/cmd"):
            v.put(key, b"from the control node")
        drv.put("rov/rov1/sensor/imu", b"from the driver node")
        assert wait_until(lambda: len(at_vehicle) >= 1 and len(at_topside) >= 3)
        time.sleep(0.5)  # anything an access list let through by mistake would have arrived by now
        token.undeclare()
    # the vehicle takes nothing from topside: operator input comes through the link node's MAVLink
    assert sorted(at_vehicle) == ["rov/rov1/sensor/imu"]  # the driver node's, over loopback
    # topside reads the vehicle's telemetry, not the simulator's truth or the thruster command key
    assert sorted(at_topside) == ["rov/rov1/control/status", "rov/rov1/sensor/imu", "rov/rov1/state/estimate"]


def test_a_client_without_a_certificate_is_refused(tmp_path):
    make_certificates(tmp_path)
    d = str(tmp_path)
    ep = f"tls/127.0.0.1:{free_loopback_port()}"
    tls = "transport/link/tls/"
    router = load("router.json5", {"listen/endpoints": [ep], tls + "root_ca_certificate": f"{d}/ca.pem",
                                   tls + "listen_certificate": f"{d}/router.pem",
                                   tls + "listen_private_key": f"{d}/router-key.pem"})
    anonymous = load("topside.json5", {"connect/endpoints": [ep], "connect/timeout_ms": 1500,
                                       tls + "root_ca_certificate": f"{d}/ca.pem",
                                       tls + "connect_certificate": None, tls + "connect_private_key": None})
    with zenoh.open(router):
        with pytest.raises(zenoh.ZError, match="Unable to connect"):
            zenoh.open(anonymous)
