"""``rov-hil link --config FILE``: the vehicle's operator-link node, from the vehicle's runtime file.

``[link]`` holds the node's settings and ``control.operator`` names the operator config whose
``[operator]`` table sets the MAVLink side (ids, allow-list, signing key file, rates, URL; ``--gcs``
or ``link.url`` override the URL) (:func:`rov_hil.runtime.node_config.load_link_config`). The node
itself is :class:`drivers.mavlink.link_node.LinkNode`; it connects to the control node's Zenoh
endpoint, so it may start before or after it. ``--start-on-stdin`` as the driver's. SIGINT and
SIGTERM stop it; the control node's GCS failsafe then acts once the heartbeats stop coming.
``--tlog FILE`` (or ``link.outputs.tlog``) logs the link's traffic both ways as a ``.tlog``.
"""

from __future__ import annotations


from rov_hil_app.jobs.driver import LINGER_S
from rov_hil_app.jobs.run import add_node_arguments, serve_node_process


def cmd_link(a) -> int:
    """The operator-link node process."""
    from drivers.mavlink.link_node import LinkNode  # noqa: PLC0415
    from drivers.mavlink.operator_link import OperatorLink, load_link_settings  # noqa: PLC0415
    from rov_hil import __version__  # noqa: PLC0415
    from rov_hil.runtime.node_config import load_link_config  # noqa: PLC0415

    cfg = load_link_config(a.config)
    settings = load_link_settings(cfg.operator, url=a.gcs or cfg.url or None)
    vid, name = cfg.node.vehicle_id, cfg.node.name
    tlog = a.tlog or cfg.tlog_path

    def make(session, now):
        link = OperatorLink(settings, remote_parameters=True, software_version=__version__, tlog_path=tlog)
        return LinkNode(link, session, vid, name=name,
                        control_node=cfg.control_node, poll_period=cfg.poll_period_s, now=now)

    report = serve_node_process(cfg, a, make, linger_s=LINGER_S,
                                info=lambda node: {"url": settings.url, "port": (node.link.local_address or ("", 0))[1]},
                                summary=lambda: {"url": settings.url})
    print(f"link node {vid}/{name} ({settings.url}): stopped: {report.stop_reason}; "
          f"{report.link_stats.get('datagrams', 0)} datagrams, {sum(report.link_drops.values())} dropped; "
          f"{report.acknowledged} verdicts relayed"
          + (f"; tlog stopped: {report.tlog['error']}" if report.tlog.get("error") else ""), flush=True)
    return 0


def add_parser(subparsers) -> None:
    """``rov-hil link --config FILE``."""
    p = subparsers.add_parser("link", help="the MAVLink operator-link node (ground station ↔ Zenoh) from a runtime file")
    add_node_arguments(p)
    p.add_argument("--gcs", default=None,
                   help="ground-station connection string, overriding link.url and [operator] url "
                        "(e.g. udpin:127.0.0.1:14550)")
    p.add_argument("--tlog", default=None,
                   help="write the link's MAVLink traffic, both ways, to this .tlog file (overrides "
                        "link.outputs.tlog; pymavlink, mavlogdump.py and MAVExplorer read it)")
    p.set_defaults(func=cmd_link)
