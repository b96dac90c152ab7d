"""``rov-hil link --config FILE``: the vehicle's operator-link node, from the vehicle's runtime file.

``[link]`` holds the node's settings and ``control.operator`` names the operator config whose
``[operator]`` table sets the MAVLink side (ids, allow-list, signing key file, rates, URL; ``--gcs``
or ``link.url`` override the URL) (:func:`rov_hil.runtime.node_config.load_link_config`). The node
itself is :class:`drivers.mavlink.link_node.LinkNode`; it connects to the control node's Zenoh
endpoint, so it may start before or after it. ``--start-on-stdin`` as the driver's. SIGINT and
SIGTERM stop it; the control node's GCS failsafe then acts once the heartbeats stop coming.
"""

from __future__ import annotations

import sys
import time

from rov_hil.runtime.realtime import apply_process
from rov_hil_app.jobs.driver import LINGER_S
from rov_hil_app.jobs.run import TimeBase, serve_node, write_json


def cmd_link(a) -> int:
    """The operator-link node process."""
    from drivers.mavlink.link_node import LinkNode  # noqa: PLC0415
    from drivers.mavlink.operator_link import OperatorLink, load_link_settings  # noqa: PLC0415
    from rov_hil.runtime.node_config import load_link_config  # noqa: PLC0415
    from rov_hil.runtime.zenoh_session import open_session  # noqa: PLC0415

    cfg = load_link_config(a.config)
    settings = load_link_settings(cfg.operator, url=a.gcs or cfg.url or None)
    process_report = apply_process(cfg.runtime.process_cpus, cfg.runtime.process_fifo_priority)
    if cfg.runtime.gil_switch_interval_s > 0:
        sys.setswitchinterval(cfg.runtime.gil_switch_interval_s)
    duration = cfg.node.duration_s if a.duration is None else float(a.duration)
    vid, name = cfg.node.vehicle_id, cfg.node.name
    tb = TimeBase()
    t_wall0 = time.perf_counter()
    with open_session(cfg.zenoh) as session:
        node = LinkNode(OperatorLink(settings, remote_parameters=True), session, vid, name=name,
                        control_node=cfg.control_node, poll_period=cfg.poll_period_s, now=tb.now)
        serve_node(node, name, vid, start_on_stdin=a.start_on_stdin, start_timeout_s=cfg.start_timeout_s,
                   duration=duration, tb=tb, linger_s=LINGER_S,
                   info=lambda: {"url": settings.url, "port": (node.link.local_address or ("", 0))[1]})
    report = node.finish_report()
    write_json(cfg.summary_path, {"node": name, "config": cfg.label, "vehicle_id": vid, "url": settings.url,
                                  "epoch_ns": tb.epoch_ns, "wall_time_s": time.perf_counter() - t_wall0,
                                  "process": process_report.as_dict(), "report": report.as_dict()})
    print(f"link node {vid}/{name} ({settings.url}): stopped: {report.stop_reason}; "
          f"{report.link_stats.get('datagrams', 0)} datagrams, {sum(report.link_drops.values())} dropped; "
          f"{report.acknowledged} verdicts relayed", flush=True)
    return 0


def add_parser(subparsers) -> None:
    """``rov-hil link --config FILE``."""
    p = subparsers.add_parser("link", help="the MAVLink operator-link node (ground station ↔ Zenoh) from a runtime file")
    p.add_argument("--config", required=True, help="the vehicle's runtime file (its [link] table and control.operator)")
    p.add_argument("--gcs", default=None,
                   help="ground-station connection string, overriding link.url and [operator] url "
                        "(e.g. udpin:127.0.0.1:14550)")
    p.add_argument("--duration", type=float, default=None, help="[s] override node.duration_s (0 = until stopped)")
    p.add_argument("--start-on-stdin", action="store_true",
                   help="print 'ready {...}' when listening, then wait for 'start <epoch_ns>' on stdin (launchers)")
    p.set_defaults(func=cmd_link)
