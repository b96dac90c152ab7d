"""``rov-hil credentials --out DIR [--uplink-cn CN]``: one deployment's Zenoh credentials and the hub's access list.

Writes a fresh random password per node (``control.toml``, ``driver.toml``, ``link.toml``; with
``--loop-test`` also ``firmware_sim.toml`` and the ``sim/*`` keys), the hub's users dictionary
(``users``) and ``access.json`` (:mod:`rov_hil.runtime.zenoh_access`), each mode 0600 in a folder
of mode 0700. Make them on the machine they are for, never commit them; ``rov-hil sil`` makes
throwaway ones in its run folder by itself.
"""

from __future__ import annotations


def cmd_credentials(a) -> int:
    from rov_hil.contract import keys  # noqa: PLC0415
    from rov_hil.errors import ConfigError  # noqa: PLC0415
    from rov_hil.runtime.zenoh_access import write_credentials  # noqa: PLC0415

    try:
        keys.vehicle_all(a.vehicle_id)
    except ValueError as exc:
        raise ConfigError(f"--vehicle-id: {exc}") from None
    files = write_credentials(a.out, a.vehicle_id, loop_test=a.loop_test, uplink_cn=a.uplink_cn, force=a.force)
    nodes = ", ".join(n for n in files if n != "access")
    print(f"wrote {a.out}/: credentials of {nodes} (name each in its node's [zenoh] credentials), the hub's "
          f"access list {files['access'].name} and users dictionary (the hub's [zenoh] access); mode 0600, "
          "keep them off version control")
    return 0


def add_parser(subparsers) -> None:
    """``rov-hil credentials --out DIR [--vehicle-id ID] [--loop-test] [--force]``."""
    p = subparsers.add_parser("credentials", help="make one deployment's Zenoh credentials and the hub's access list")
    p.add_argument("--out", required=True, help="folder to write them into (made with mode 0700)")
    p.add_argument("--vehicle-id", default="rov1", help="key segment rov/<id>/... the access list is for")
    p.add_argument("--loop-test", action="store_true",
                   help="also the simulated vehicle (firmware_sim) and the sim/* keys, for loop tests by hand")
    p.add_argument("--uplink-cn", default=None,
                   help="certificate common name of the tether router the vehicle's hub connects to over TLS "
                        "(e.g. router.rov-hil): the hub sends it the vehicle's telemetry and takes nothing from it")
    p.add_argument("--force", action="store_true", help="replace credentials already in --out")
    p.set_defaults(func=cmd_credentials)
