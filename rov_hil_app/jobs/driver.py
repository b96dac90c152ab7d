"""``rov-hil driver --config FILE``: the vehicle's bus driver node, from the vehicle's runtime file.

The file's ``[bus]`` chooses the driver (DroneCAN over any python-can interface, or the MAVLink
I/O board) and ``[driver]`` the node's settings (:func:`rov_hil.runtime.node_config.load_driver_config`);
the node itself is :class:`drivers.node.DriverNode`. It connects to the control node's Zenoh
endpoint, so it may start before or after the control node: until the first command it holds the
thrusters neutral.

With ``--start-on-stdin`` (launchers) it prints ``ready {...}`` once its subscriber, publishers and
token exist and waits for ``start <epoch_ns>``: ``t = 0`` of its time base, shared with the other
nodes of the run. Without it the time base is the host's monotonic clock, as the control node's.
SIGINT and SIGTERM stop it; its last bus write is a neutral command. With ``[clock] mode =
"lockstep"`` (loop tests against the simulated bus) the bus's time syncs pace it on simulated time and
it serves until the control node is gone (:mod:`drivers.node`).
"""

from __future__ import annotations


from rov_hil_app.jobs.run import add_node_arguments, serve_node_process
from rov_hil_app.report.text import ms

LINGER_S = 1.0  # [s] launcher runs: serve the bus this long past the run's duration (neutral once control ends)


def cmd_driver(a) -> int:
    """The driver node process."""
    import drivers.factory as factory  # noqa: PLC0415
    from drivers.node import DriverNode  # noqa: PLC0415
    from rov_hil.runtime.node_config import load_driver_config  # noqa: PLC0415

    cfg = load_driver_config(a.config)
    driver = factory.make_thruster_bus(cfg.bus)
    vid, name = cfg.node.vehicle_id, cfg.node.name
    period = None
    if cfg.lockstep:
        from rov_hil.config import load_vehicle  # noqa: PLC0415

        period = 1.0 / (cfg.rate_hz or load_vehicle(cfg.node.vehicle).control_rate_hz)

    def make(session, now):
        return DriverNode(driver, session, vid, name=name, control_node=cfg.control_node,
                          command_timeout=cfg.command_timeout_s, poll_period=cfg.poll_period_s,
                          neutral_period=cfg.neutral_period_s, now=now, lockstep_period=period,
                          start_timeout=cfg.start_timeout_s)

    report = serve_node_process(cfg, a, make, linger_s=LINGER_S, until_stopped=cfg.lockstep,
                                info=lambda node: {"bus": cfg.bus.get("kind")},
                                summary=lambda: {"bus_config": cfg.bus_label, "bus": cfg.bus.get("kind")})
    age = report.command_age
    print(f"driver node {vid}/{name} ({cfg.bus.get('kind')}): stopped: {report.stop_reason}; commands "
          f"{report.commands_written} written, {report.neutral_written} neutral of its own; command age p99 "
          f"{ms(age.get('p99_s'))} ms; bus drops {sum(report.bus_drops.values())}", flush=True)
    return 0


def add_parser(subparsers) -> None:
    """``rov-hil driver --config FILE``."""
    p = subparsers.add_parser("driver", help="the bus driver node (DroneCAN or MAVLink I/O board) from a runtime file")
    add_node_arguments(p)
    p.set_defaults(func=cmd_driver)
