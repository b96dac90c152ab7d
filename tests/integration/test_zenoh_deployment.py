"""The multi-host example configs, run for real on loopback: mTLS to a router and its access-control list.

``config/zenoh/{router,vehicle,topside}.json5`` are loaded as they are; only the router address
(moved to ``tls/127.0.0.1:<free port>``) and the certificate paths (made here with ``openssl``, as
``docs/deployment.md`` says) are replaced. A Python Zenoh session in router mode stands in for
``zenohd``. Multicast scouting stays off in all three.
"""

import json
import shutil
import subprocess
import time
from pathlib import Path

import pytest
import zenoh

from rov_hil.runtime.zenoh_session import free_loopback_port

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


def wait_until(pred, timeout=5.0):
    deadline = time.monotonic() + timeout
    while not pred():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)
    return True


def test_router_acl_and_mtls_between_vehicle_and_topside(tmp_path):
    make_certificates(tmp_path)
    d = str(tmp_path)
    ep = f"tls/127.0.0.1:{free_loopback_port()}"
    tls = "transport/link/tls/"
    router = load("router.json5", {"listen/endpoints": [ep], tls + "root_ca_certificate": f"{d}/ca.pem",
                                   tls + "listen_certificate": f"{d}/router.pem",
                                   tls + "listen_private_key": f"{d}/router-key.pem"})
    client = {tls + "root_ca_certificate": f"{d}/ca.pem", "connect/endpoints": [ep]}
    vehicle = load("vehicle.json5", {**client, "listen/endpoints": [], tls + "connect_certificate": f"{d}/vehicle.pem",
                                     tls + "connect_private_key": f"{d}/vehicle-key.pem"})
    topside = load("topside.json5", {**client, "connect/timeout_ms": 5000,
                                     tls + "connect_certificate": f"{d}/topside.pem",
                                     tls + "connect_private_key": f"{d}/topside-key.pem"})
    remote = zenoh.Locality.REMOTE  # count only what crossed the router, not a session's own puts
    with zenoh.open(router), zenoh.open(vehicle) as v, zenoh.open(topside) as t:
        assert wait_until(lambda: list(v.info.routers_zid()) and list(t.info.routers_zid()))
        at_vehicle, at_topside, alive = [], [], []
        v.declare_subscriber("rov/rov1/**", lambda s: at_vehicle.append(str(s.key_expr)), allowed_origin=remote)
        t.declare_subscriber("rov/**", lambda s: at_topside.append(str(s.key_expr)), allowed_origin=remote)
        t.liveliness().declare_subscriber("rov/*/alive/**", lambda s: alive.append(str(s.key_expr)), history=True)
        token = v.liveliness().declare_token("rov/rov1/alive/control")
        assert wait_until(lambda: alive == ["rov/rov1/alive/control"])
        time.sleep(0.3)  # subscriber declarations have crossed the router
        for key in ("rov/rov1/operator/input", "rov/rov1/setpoint", "rov/rov1/actuator/thrusters/cmd",
                    "rov/rov1/sim/clock", "rov/rov1/sensor/imu"):
            t.put(key, b"from topside")
        for key in ("rov/rov1/sensor/imu", "rov/rov1/control/status", "rov/rov1/state/estimate",
                    "rov/rov1/sim/truth", "rov/rov1/actuator/thrusters/cmd"):
            v.put(key, b"from vehicle")
        assert wait_until(lambda: len(at_vehicle) >= 2 and len(at_topside) >= 3)
        time.sleep(0.3)  # anything the ACL let through by mistake would have arrived by now
        token.undeclare()
    # the vehicle hears the operator keys only: never thruster commands or sensor data from topside
    assert sorted(at_vehicle) == ["rov/rov1/operator/input", "rov/rov1/setpoint"]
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
