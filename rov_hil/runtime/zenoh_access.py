"""Who may join the vehicle's Zenoh hub, and what each node may say there.

Every node process authenticates to the hub with a Zenoh user name and password
(``transport/auth/usrpwd``); the hub holds the users dictionary and an access-control list made
from :data:`rov_hil.contract.keys.NODE_PUBLISHES`, default deny. A session without valid
credentials is refused when it connects, so it can neither put nor hear anything; an authenticated
node can put only its own keys (the control node the thruster commands, the driver node the
sensors and ESC status, the operator-link node the operator keys), declare only its own liveliness
token, and subscribe to the vehicle's keys.

Files (:func:`write_credentials`, the command ``rov-hil credentials --out DIR``), all mode 0600:

``<node>.toml``   one per node: ``user`` (= the node's name) and ``password``; named by the node's
                  ``[zenoh] credentials`` when it is a client of the hub (the hub itself needs none).
``users``         the hub's dictionary, ``user:password`` per line (Zenoh's ``dictionary_file``).
``access.json``   the hub's access: ``vehicle_id``, ``dictionary_file`` (relative to this file) and
                  Zenoh's ``access_control`` table; named by the hub's ``[zenoh] access``.

Credentials are made per deployment and never committed; loop tests make throwaway ones in their run
folder. A file readable by group or others is refused, as ssh refuses a private key.
"""

from __future__ import annotations

import json
import os
import secrets
import stat
from dataclasses import dataclass
from pathlib import Path

from rov_hil.config import parse_toml
from rov_hil.contract import keys
from rov_hil.errors import ConfigError

#: the nodes of a vehicle, and those a loop test adds
VEHICLE_NODES = tuple(keys.NODE_PUBLISHES)
LOOP_TEST_NODES = VEHICLE_NODES + tuple(n for n in keys.LOOP_TEST_PUBLISHES if n not in keys.NODE_PUBLISHES)
USERS_FILE = "users"
ACCESS_FILE = "access.json"
#: every message type of Zenoh's access control; authenticated nodes receive all of them (egress)
_ALL_MESSAGES = ("put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
                 "liveliness_token", "declare_liveliness_subscriber", "liveliness_query")


@dataclass(frozen=True)
class Credentials:
    """One node's Zenoh user and password."""

    user: str
    password: str

    def __repr__(self) -> str:  # never print a password
        return f"Credentials(user={self.user!r}, password=<hidden>)"


def _check_private(path: Path, what: str) -> None:
    if not path.is_file():
        raise ConfigError(f"{what} {str(path)!r} does not exist (make it with `rov-hil credentials --out DIR`)")
    mode = stat.S_IMODE(path.stat().st_mode)
    if mode & 0o077:
        raise ConfigError(f"{what} {str(path)!r} is readable by others (mode {mode:04o}): chmod 600 it")


def load_credentials(path: str | Path) -> Credentials:
    """Read a node's credentials file (``user``, ``password``).

    Raises
    ------
    ConfigError
        If the file is missing, readable by group or others, or lacks a field.
    """
    p = Path(path)
    _check_private(p, "zenoh credentials file")
    data = parse_toml(str(p), p.read_text())
    user, password = data.get("user"), data.get("password")
    if not (isinstance(user, str) and user and isinstance(password, str) and password) or set(data) != {"user",
                                                                                                          "password"}:
        raise ConfigError(f"{p}: a credentials file holds exactly user = \"...\" and password = \"...\"")
    if ":" in user or ":" in password:
        raise ConfigError(f"{p}: user and password must not contain ':'")
    return Credentials(user, password)


@dataclass(frozen=True)
class HubAccess:
    """The hub's users dictionary and access-control list (``access.json``)."""

    vehicle_id: str
    dictionary_file: Path  # absolute
    access_control: dict


def load_access(path: str | Path) -> HubAccess:
    """Read the hub's ``access.json``; the dictionary is found relative to it.

    Raises
    ------
    ConfigError
        If either file is missing or readable by others, or the content is not an access file.
    """
    p = Path(path)
    _check_private(p, "zenoh access file")
    try:
        data = json.loads(p.read_text())
        vid, dictionary, acl = data["vehicle_id"], data["dictionary_file"], data["access_control"]
    except (ValueError, KeyError, TypeError) as exc:
        raise ConfigError(f"{p}: not an access file of `rov-hil credentials` ({exc!r})") from None
    if not (isinstance(acl, dict) and acl.get("enabled") is True and acl.get("default_permission") == "deny"):
        raise ConfigError(f"{p}: access_control must be enabled with default_permission = \"deny\"")
    d = (p.parent / dictionary).resolve()
    _check_private(d, "zenoh users dictionary")
    return HubAccess(str(vid), d, acl)


#: what the vehicle's hub sends up to the tether router (``uplink_cn``): its telemetry, never the
#: thruster commands or the simulator's keys
UPLINK_TELEMETRY = (keys.sensor_arm, keys.sensor_imu, keys.sensor_depth, keys.thrusters_status, keys.state_estimate,
                    keys.control_status, keys.control_event, keys.operator_result)


def access_control(vehicle_id: str, nodes: tuple[str, ...] = VEHICLE_NODES, *, loop_test: bool = False,
                   uplink_cn: str | None = None) -> dict:
    """Zenoh's ``access_control`` table of one vehicle's hub: each node (a Zenoh user of its name)
    may put only its own keys (:data:`~rov_hil.contract.keys.NODE_PUBLISHES`, plus
    :data:`~rov_hil.contract.keys.LOOP_TEST_PUBLISHES` with ``loop_test``), declare only its own
    liveliness token and queryables, and subscribe to and receive the vehicle's keys. Default deny.

    ``uplink_cn``: the certificate common name of the tether router the hub connects to over TLS
    (multi-host, ``docs/deployment.md``). Topside then subscribes through it and receives
    :data:`UPLINK_TELEMETRY` and the liveliness tokens; nothing it puts is taken (operator input
    comes through the link node's MAVLink, with its signing and allow-list).
    """
    table = {n: tuple(keys.NODE_PUBLISHES.get(n, ())) + (tuple(keys.LOOP_TEST_PUBLISHES.get(n, ())) if loop_test else ())
             for n in nodes}
    unknown = [n for n, types in table.items() if not types]
    if unknown:
        raise ValueError(f"nodes {unknown} publish nothing{'' if loop_test else ' outside loop tests'}")
    everything = keys.vehicle_all(vehicle_id)
    rules = [
        {"id": "observe", "permission": "allow", "flows": ["ingress"],
         "messages": ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"],
         "key_exprs": [everything]},
        {"id": "hear", "permission": "allow", "flows": ["egress"], "messages": list(_ALL_MESSAGES),
         "key_exprs": [everything]},
    ]
    subjects, policies = [], []
    for node, types in table.items():
        own = [f"{node}-puts", f"{node}-alive"]
        rules.append({"id": own[0], "permission": "allow", "flows": ["ingress"], "messages": ["put"],
                      "key_exprs": sorted({keys.key_for(tp, vehicle_id) for tp in types})})
        rules.append({"id": own[1], "permission": "allow", "flows": ["ingress"], "messages": ["liveliness_token"],
                      "key_exprs": [keys.alive(vehicle_id, node)]})
        served = [k(vehicle_id) for k in keys.NODE_QUERYABLES.get(node, ())]
        if served:
            own.append(f"{node}-serves")
            rules.append({"id": own[-1], "permission": "allow", "flows": ["ingress"],
                          "messages": ["declare_queryable", "reply"], "key_exprs": served})
        asked = [k(vehicle_id) for k in keys.NODE_QUERIES.get(node, ())]
        if asked:
            own.append(f"{node}-asks")
            rules.append({"id": own[-1], "permission": "allow", "flows": ["ingress"], "messages": ["query"],
                          "key_exprs": asked})
        subjects.append({"id": node, "usernames": [node]})
        policies.append({"id": node, "subjects": [node], "rules": ["observe", "hear"] + own})
    if uplink_cn is not None:
        rules.append({"id": "uplink-telemetry", "permission": "allow", "flows": ["egress"], "messages": ["put"],
                      "key_exprs": [k(vehicle_id) for k in UPLINK_TELEMETRY]})
        rules.append({"id": "uplink-alive", "permission": "allow", "flows": ["egress"],
                      "messages": ["liveliness_token", "reply"], "key_exprs": [keys.alive_all(vehicle_id)]})
        subjects.append({"id": "uplink", "cert_common_names": [uplink_cn]})
        policies.append({"id": "uplink", "subjects": ["uplink"], "rules": ["observe", "uplink-telemetry",
                                                                             "uplink-alive"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def _write_private(path: Path, text: str) -> None:
    """Create ``path`` with mode 0600 from the start (never readable by others, not even briefly)."""
    path.unlink(missing_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(text)


def write_credentials(out: str | Path, vehicle_id: str = "rov1", *, loop_test: bool = False,
                      uplink_cn: str | None = None, force: bool = False) -> dict[str, Path]:
    """Make one deployment's credentials in ``out``: a fresh random password per node.

    Writes ``<node>.toml`` for the vehicle's nodes (``control``, ``driver``, ``link``; with
    ``loop_test`` also ``firmware_sim``, and the ``sim/*`` keys in the ACL), the hub's ``users``
    dictionary and ``access.json`` (with ``uplink_cn``, the tether router's telemetry rules:
    :func:`access_control`), each mode 0600, the folder 0700.

    Returns
    -------
    dict
        Node name → its credentials file, and ``"access"`` → the access file.

    Raises
    ------
    ConfigError
        If ``out`` already holds credentials and ``force`` is not set (a deployment's passwords are
        not replaced by accident).
    """
    keys.vehicle_all(vehicle_id)  # a valid key segment, or ValueError
    d = Path(out)
    nodes = LOOP_TEST_NODES if loop_test else VEHICLE_NODES
    if (d / ACCESS_FILE).exists() and not force:
        raise ConfigError(f"{d} already holds credentials ({ACCESS_FILE}); pass --force to replace them")
    d.mkdir(parents=True, exist_ok=True)
    os.chmod(d, 0o700)
    made = {n: Credentials(n, secrets.token_hex(24)) for n in nodes}
    files: dict[str, Path] = {}
    for n, c in made.items():
        files[n] = d / f"{n}.toml"
        _write_private(files[n], f"# Zenoh credentials of node {n!r} of vehicle {vehicle_id!r} (rov-hil credentials); "
                                 "secret, never commit\n"
                                 f"user = {json.dumps(c.user)}\npassword = {json.dumps(c.password)}\n")
    _write_private(d / USERS_FILE, "".join(f"{c.user}:{c.password}\n" for c in made.values()))
    files["access"] = d / ACCESS_FILE
    _write_private(files["access"], json.dumps({
        "vehicle_id": vehicle_id, "dictionary_file": USERS_FILE, "loop_test": loop_test,
        "access_control": access_control(vehicle_id, nodes, loop_test=loop_test, uplink_cn=uplink_cn)},
        indent=2) + "\n")
    return files


def usrpwd_config(credentials: str | Path | None, access: str | Path | None) -> dict:
    """The ``transport/auth/usrpwd`` table of a session: a client's user and password, or the users
    dictionary the hub checks every connecting session against.

    The hub presents nothing itself: a session with a user and password asks every session it
    connects to for the same authentication, and a router across hosts, which authenticates by
    certificate, then refuses the link (checked with eclipse-zenoh 1.10).
    """
    if access is not None:
        return {"dictionary_file": str(load_access(access).dictionary_file)}
    if credentials is not None:
        c = load_credentials(credentials)
        return {"user": c.user, "password": c.password}
    return {}


def check_node_identity(settings, node_name: str, label: str) -> None:
    """A node process joins the vehicle only authenticated, under its own name; a node that listens
    (the hub) only with the access file that checks who connects.

    ``settings`` is the node's :class:`~rov_hil.runtime.zenoh_session.ZenohSettings`.

    Raises
    ------
    ConfigError
        Naming the file and the missing or mismatched key.
    """
    if settings.listens:
        if settings.access is None:
            raise ConfigError(f"{label}: [zenoh] listens on {list(settings.listen or ['tcp/127.0.0.1:0'])} without "
                              "[zenoh] access: the hub must check every session that connects (access.json of "
                              "rov-hil credentials)")
        load_access(settings.access)
        return
    if settings.credentials is None:
        raise ConfigError(f"{label}: [zenoh] credentials is needed: a node process authenticates to the vehicle's "
                          "hub (make the files with `rov-hil credentials --out DIR`, docs/deployment.md)")
    user = load_credentials(settings.credentials).user
    if user != node_name:
        raise ConfigError(f"{label}: [zenoh] credentials {settings.credentials!r} are user {user!r}, not this "
                          f"node {node_name!r}: the hub's access list knows each node by its name")
