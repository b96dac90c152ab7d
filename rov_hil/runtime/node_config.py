"""Configuration of one node process: ``rov-hil run``, ``driver``, ``link`` and ``firmware-sim``.

The vehicle's runtime file holds the control node, its bus driver node (``[bus]``, ``[driver]``)
and its operator-link node (``[link]``): ``rov-hil run --config FILE``, ``rov-hil driver --config
FILE`` and ``rov-hil link --config FILE`` read the same file.

A node file is TOML, data only, with a unit in every key. Tables (every key optional unless said):

``[node]``
    ``vehicle_id`` (key segment of ``rov/<id>/...``, default ``rov1``), ``vehicle`` (packaged vehicle
    name or TOML path, default ``bluerov2_heavy``), ``name`` (liveliness token
    ``rov/<id>/alive/<name>``), ``duration_s`` (stop after this; 0 = run until stopped).
``[control]`` (control node only)
    ``controller``, ``adaptation_sign``, ``scenario`` (the AUTO reference), ``reference`` (its
    form: ``shaped``, the default, or ``paper``; docs/control.md), ``estimator``
    (``truth`` is for simulation only), ``rate_hz`` (default: the vehicle's ``control.rate_hz``),
    ``arm_on_start``, ``operator`` (an operator config, ``config/operator/<name>.toml``: modes,
    arming and failsafes from the operator keys; ``""`` = none, the core stays in AUTO),
    ``input_timeout_periods`` (truth estimator: stale after this many periods without
    ``sim/truth``), ``sensor_max_age_s`` (mailbox staleness bound of the sensor keys).
``[sim]`` (simulated vehicle only)
    ``conditions``, ``seed``, ``disturbance``, ``sensors`` (simulated arm/IMU/depth on their keys),
    ``rate_hz``, ``esc_timeout_s`` (simulated ESCs stop when no command arrived for this long),
    ``max_catchup_periods`` (real time: plant steps integrated after a late tick, at most),
    ``bus`` (``""``: the samples on the contract keys; ``can``: the simulated DroneCAN devices on an
    emulated slcan adapter whose pty is linked at ``bus_link``; ``mavlink``: the simulated I/O board
    on UDP ``127.0.0.1:bus_port``, the sensors on their keys), ``can_log`` (candump log of the
    simulated CAN bus, ``""`` = none). ``[sim.faults]`` (with a bus): ``power_off`` (``[[index,
    t_s], ...]``: that ESC, or the I/O board, loses power at simulated time ``t_s``),
    ``fuzz_frames``, ``fuzz_per_tick``, ``fuzz_start_s``, ``fuzz_seed`` (CAN: random and mutated
    frames injected beside the devices'). ``operator_script`` (loop tests, default ``false``: the
    simulator plays a connected ground station on the operator keys, :mod:`firmware_sim.operator_script`).
``[clock]``
    ``mode`` (``lockstep`` or ``wall``), ``phase_s`` (wall: tick this long after the period grid),
    ``trigger`` (control node, wall: start each tick when its sample on this channel has arrived,
    :mod:`rov_hil.runtime.trigger`; ``imu``, ``arm``, ``depth``, ``truth`` or ``""`` = at the
    deadline), ``trigger_timeout_s`` (the tick runs at the deadline plus this at the latest),
    ``trigger_window_s`` (0 = from the vehicle's ``[sensors]`` spec: latency + sample period),
    ``spin_s`` (wall: busy-wait the end of each sleep, at most a fifth of the period:
    :data:`rov_hil.runtime.clock.MAX_SPIN_SHARE`), ``start_timeout_s`` (bound of the wait for
    the other side), ``lockstep_timeout_s`` (bound of each lockstep wait once running),
    ``stop_when_gone`` (name of a node whose vanished liveliness token ends the run; ``""`` = none).
``[zenoh]``
    See :meth:`rov_hil.runtime.zenoh_session.ZenohSettings.from_section`. A node process that
    listens (the hub) needs ``access``, every other one ``credentials`` (its Zenoh user, which must be
    the node's name): :func:`rov_hil.runtime.zenoh_access.check_node_identity`; the files are made by
    ``rov-hil credentials``.
``[recorder]`` (control node only)
    ``path`` (MCAP flight log, ``""`` = none), ``flush_period_s`` (≤ 1), ``fsync``, ``on_error``
    (``continue``: a failed log never stops the loop, the failure is reported and ``rov-hil run``
    exits with code 3 at its end; ``stop``: the loop stops, the ESCs stop on their timeout).
``[bus]`` (control and driver node)
    The thruster / sensor bus of the vehicle: ``config`` names a bus file (``config/buses/<name>.toml``
    or a path) whose ``[bus]`` table is used, or the table holds ``kind`` and its sub-table inline
    (:func:`drivers.factory.make_thruster_bus` validates it). With a ``[bus]`` the control node
    watches the driver node's liveliness and reports every thruster failed while it is gone.
``[driver]`` (driver node)
    ``name`` (its liveliness token, default ``driver``), ``in_process`` (``true``: no driver node;
    the control node drives the bus itself, the one-process vehicle), ``command_timeout_s`` (neutral once the
    newest command is older), ``poll_period_s`` (longest sleep between two bus reads),
    ``neutral_period_s`` (period of its own neutral commands), ``start_timeout_s``; sub-tables
    ``[driver.zenoh]`` (default: a client of the control node's ``[zenoh] listen`` endpoints, its
    credentials ``<name>.toml`` in the folder of the control node's ``[zenoh] access``),
    ``[driver.runtime]`` (as ``[runtime]``) and ``[driver.outputs]`` (``summary``).
``[link]`` (operator-link node)
    ``name`` (its liveliness token, default ``link``), ``url`` (the ground-station connection string;
    ``""`` = ``[operator] url`` of the operator config that ``control.operator`` names, which the
    link needs), ``poll_period_s`` (longest sleep between two reads of the link), ``start_timeout_s``;
    sub-tables ``[link.zenoh]``, ``[link.runtime]`` and ``[link.outputs]`` as the driver's, whose
    ``tlog`` names the ``.tlog`` of the link's traffic (default: none).
``[outputs]``
    ``timeseries`` (control node: ``timeseries.csv`` of the run, needs ``sim/truth``), ``trace``
    (simulated vehicle: per-tick ESC output and thrust, CSV), ``summary`` (the node's report, JSON);
    ``""`` = not written.
``[runtime]``
    ``gil_switch_interval_s`` (interpreter thread switch interval; 0 = leave the default),
    ``process_cpus`` (CPUs of the whole process, every thread included, set at start before any
    thread exists; ``[]`` = leave it), ``process_fifo_priority`` (SCHED_FIFO 1..99 of every thread
    of the process, likewise, so Zenoh's I/O threads inherit it; absent = normal scheduling; both by
    :func:`rov_hil.runtime.realtime.apply_process`), ``recorder_fifo_priority`` (the flight
    recorder's writer thread, below the loop's) and the ``[runtime.realtime]`` table of the loop
    thread, :class:`~rov_hil.runtime.realtime.RealtimeSettings`.

Relative paths are taken relative to the working directory of the process.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from rov_hil.config import DEFAULT_VEHICLE, Section, load_bus_table, parse_toml
from rov_hil.contract import keys
from rov_hil.control.factory import CONTROLLERS
from rov_hil.control.reference import REFERENCE_FORMS, SCENARIOS
from rov_hil.errors import ConfigError
from rov_hil.runtime.realtime import RealtimeSettings
from rov_hil.runtime.trigger import TRIGGER_CHANNELS
from rov_hil.runtime.zenoh_session import ZenohSettings

CLOCK_MODES = ("lockstep", "wall")
_TABLES_CONTROL = {"node", "control", "clock", "zenoh", "recorder", "outputs", "runtime", "bus", "driver", "link"}
_TABLES_SIM = {"node", "sim", "clock", "zenoh", "outputs", "runtime"}


def _choice(s: Section, key: str, default: str, choices) -> str:
    v = s.string(key, default)
    if v not in choices:
        raise ConfigError(f"{s.label}: {s.path}.{key} = {v!r} must be one of {', '.join(choices)}")
    return v


def _path(s: Section, key: str) -> Path | None:
    v = s.string(key, "") if s.has(key) else ""
    return Path(v) if v else None


@dataclass(frozen=True)
class NodeSection:
    """``[node]``: which vehicle, which node, for how long."""

    vehicle_id: str = "rov1"
    vehicle: str = DEFAULT_VEHICLE
    name: str = "control"
    duration_s: float = 0.0  # [s] 0 = until stopped

    @classmethod
    def from_section(cls, s: Section, default_name: str) -> "NodeSection":
        s.check_keys({"vehicle_id", "vehicle", "name", "duration_s"})
        out = cls(s.string("vehicle_id", "rov1"), s.string("vehicle", DEFAULT_VEHICLE),
                  s.string("name", default_name), s.number("duration_s", 0.0, lo=0.0))
        try:
            keys.alive(out.vehicle_id, out.name)
        except ValueError as exc:
            raise ConfigError(f"{s.label}: [node] {exc}") from None
        return out


@dataclass(frozen=True)
class ClockSection:
    """``[clock]``: lockstep with the simulator, or the wall clock."""

    mode: str = "lockstep"
    phase_s: float = 0.0  # [s] wall: deadlines at epoch + phase + k·T
    trigger: str = ""  # wall: channel whose due sample releases each tick ("" = none)
    trigger_timeout_s: float = 0.0015  # [s] wall: a triggered tick runs at deadline + this at the latest
    trigger_window_s: float = 0.0  # [s] 0 = latency + sample period of the trigger sensor
    spin_s: float = 0.0  # [s] wall: busy-wait this long at the end of each sleep
    start_timeout_s: float = 60.0  # [s] bound of the wait for the other side at start
    lockstep_timeout_s: float = 5.0  # [s] bound of each lockstep wait once running
    stop_when_gone: str = ""  # node name whose vanished token ends the run

    @property
    def lockstep(self) -> bool:
        return self.mode == "lockstep"

    @classmethod
    def from_section(cls, s: Section, default_stop: str) -> "ClockSection":
        s.check_keys({"mode", "phase_s", "trigger", "trigger_timeout_s", "trigger_window_s", "spin_s",
                  "start_timeout_s", "lockstep_timeout_s", "stop_when_gone"})
        mode = _choice(s, "mode", "lockstep", CLOCK_MODES)
        trigger = _choice(s, "trigger", "", ("",) + TRIGGER_CHANNELS)
        if trigger and mode == "lockstep":
            raise ConfigError(f"{s.label}: [clock] trigger = {trigger!r} needs mode = 'wall' "
                              "(in lockstep sim/clock releases every tick)")
        return cls(mode, s.number("phase_s", 0.0, lo=0.0), trigger,
                   s.number("trigger_timeout_s", 0.0015, lo=0.0, strict_lo=True),
                   s.number("trigger_window_s", 0.0, lo=0.0),
                   s.number("spin_s", 0.0, lo=0.0),
                   s.number("start_timeout_s", 60.0, lo=0.0, strict_lo=True),
                   s.number("lockstep_timeout_s", 5.0, lo=0.0, strict_lo=True),
                   s.string("stop_when_gone", default_stop if mode == "lockstep" else ""))


@dataclass(frozen=True)
class RuntimeSection:
    """``[runtime]``: interpreter and operating-system settings of the loop thread."""

    gil_switch_interval_s: float = 0.0  # [s] 0 = leave the interpreter's default
    process_cpus: tuple[int, ...] = ()  # CPUs of the whole process; () = leave the affinity as inherited
    process_fifo_priority: int | None = None  # SCHED_FIFO of every thread of the process; None = normal
    recorder_fifo_priority: int | None = None  # SCHED_FIFO of the flight recorder's writer thread
    realtime: RealtimeSettings = field(default_factory=RealtimeSettings)

    @classmethod
    def from_section(cls, s: Section) -> "RuntimeSection":
        s.check_keys({"gil_switch_interval_s", "process_cpus", "process_fifo_priority", "recorder_fifo_priority",
                  "realtime"})
        cpus = s.raw("process_cpus", [])
        if not (isinstance(cpus, list) and all(isinstance(c, int) and not isinstance(c, bool) and c >= 0
                                               for c in cpus)):
            raise ConfigError(f"{s.label}: runtime.process_cpus must be a list of CPU numbers ≥ 0, got {cpus!r}")
        prio = {}
        for key in ("process_fifo_priority", "recorder_fifo_priority"):
            v = prio[key] = s.raw(key, None)
            if v is not None and (isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= 99):
                raise ConfigError(f"{s.label}: runtime.{key} must be an integer 1..99, got {v!r}")
        realtime = RealtimeSettings.from_section(s.section("realtime", required=False))
        rec, loop = prio["recorder_fifo_priority"], realtime.fifo_priority
        if rec is not None and loop is not None and rec >= loop:
            raise ConfigError(f"{s.label}: runtime.recorder_fifo_priority = {rec} must be below "
                              f"runtime.realtime.fifo_priority = {loop}: a log flush must never delay a tick")
        return cls(s.number("gil_switch_interval_s", 0.0, lo=0.0), tuple(cpus), prio["process_fifo_priority"], rec,
                   realtime)


@dataclass(frozen=True)
class ControlNodeConfig:
    """Everything ``rov-hil run`` reads from its file."""

    label: str
    node: NodeSection
    clock: ClockSection
    zenoh: ZenohSettings
    runtime: RuntimeSection
    controller: str = "asmc"
    adaptation_sign: str = "corrected"
    scenario: str = "point-to-point"
    reference: str = "shaped"  # the scenario's reference form (rov_hil.control.reference.REFERENCE_FORMS)
    estimator: str = "ekf"
    rate_hz: float | None = None  # [Hz] None = the vehicle's
    arm_on_start: bool = False
    operator: str = ""  # config/operator/<name>.toml or a path; "" = no mode machine
    input_timeout_periods: float = 2.5  # [-] truth estimator staleness in control periods
    sensor_max_age_s: float = 0.1  # [s]
    recorder_path: Path | None = None
    flush_period_s: float = 0.5  # [s]
    fsync: bool = False
    recorder_on_error: str = "continue"  # continue | stop
    timeseries_path: Path | None = None
    summary_path: Path | None = None
    thruster_node: str = ""  # the driver node's name when the file has a [bus]; "" = none
    bus: dict | None = None  # [driver] in_process = true: the bus the control node drives itself


@dataclass(frozen=True)
class DriverNodeConfig:
    """Everything ``rov-hil driver`` reads from the vehicle's runtime file."""

    label: str
    node: NodeSection  # vehicle_id, vehicle, duration_s of the vehicle; name = the driver's
    bus: dict  # the resolved [bus] table (kind + its sub-table)
    bus_label: str
    zenoh: ZenohSettings
    runtime: RuntimeSection
    control_node: str = "control"
    command_timeout_s: float = 0.1  # [s]
    poll_period_s: float = 0.002  # [s]
    neutral_period_s: float = 0.02  # [s]
    start_timeout_s: float = 60.0  # [s]
    summary_path: Path | None = None
    lockstep: bool = False  # [clock] mode = "lockstep": the bus's time syncs pace the run (loop tests)
    rate_hz: float | None = None  # [Hz] control.rate_hz; None = the vehicle's (the lockstep period)


@dataclass(frozen=True)
class LinkNodeConfig:
    """Everything ``rov-hil link`` reads from the vehicle's runtime file."""

    label: str
    node: NodeSection  # vehicle_id, vehicle, duration_s of the vehicle; name = the link's
    operator: str  # the operator config (ids, signing key file, rates of [operator])
    url: str  # "" = the operator config's
    zenoh: ZenohSettings
    runtime: RuntimeSection
    control_node: str = "control"
    poll_period_s: float = 0.01  # [s]
    start_timeout_s: float = 60.0  # [s]
    summary_path: Path | None = None
    tlog_path: Path | None = None  # the operator link's traffic (None: not logged)


@dataclass(frozen=True)
class SimulatorNodeConfig:
    """Everything ``rov-hil firmware-sim`` reads from its file."""

    label: str
    node: NodeSection
    clock: ClockSection
    zenoh: ZenohSettings
    runtime: RuntimeSection
    conditions: str = "paper"
    seed: int = 0
    disturbance: bool = True
    sensors: bool = False
    rate_hz: float | None = None  # [Hz] None = the vehicle's control rate
    esc_timeout_s: float = 0.25  # [s]
    max_catchup_periods: int = 20  # [-]
    bus: str = ""  # "" = the contract keys; "can" | "mavlink": the simulated devices on a bus
    bus_link: Path | None = None  # CAN: where the slcan pty is linked
    bus_port: int = 0  # MAVLink: UDP port of the I/O board on 127.0.0.1
    can_log: Path | None = None
    trace_path: Path | None = None
    summary_path: Path | None = None
    faults: dict = field(default_factory=dict)  # [sim.faults]: firmware_sim.bus_link.BusFaults fields
    fault: tuple = ()  # [[sim.fault]] tables: firmware_sim.faults.Fault, checked by faults_from_tables
    operator_script: bool = False  # loop tests: the simulator plays a connected GCS (firmware_sim.operator_script)


def _faults(s: Section, bus: str) -> dict:
    """``[sim.faults]``, checked: the keyword arguments of :class:`firmware_sim.bus_link.BusFaults`."""
    f = s.section("faults", required=False)
    f.check_keys({"power_off", "fuzz_frames", "fuzz_per_tick", "fuzz_start_s", "fuzz_seed"})
    if f.data and not bus:
        raise ConfigError(f"{f.label}: faults are injected by the simulated devices: they need sim.bus")
    power_off = []
    for entry in f.raw("power_off", []):
        ok = (isinstance(entry, list) and len(entry) == 2 and isinstance(entry[0], int)
              and not isinstance(entry[0], bool) and 0 <= entry[0] < 8 and isinstance(entry[1], (int, float))
              and not isinstance(entry[1], bool) and math.isfinite(entry[1]) and entry[1] >= 0)
        if not ok:
            raise ConfigError(f"{f.label}.power_off: entries are [index 0..7, t_s ≥ 0], got {entry!r}")
        power_off.append((float(entry[1]), int(entry[0])))
    out = {"power_off": tuple(power_off), "fuzz_frames": f.integer("fuzz_frames", 0, lo=0),
           "fuzz_per_tick": f.integer("fuzz_per_tick", 20, lo=1), "fuzz_seed": f.integer("fuzz_seed", 0, lo=0)}
    if out["fuzz_frames"] and bus != "can":
        raise ConfigError(f"{f.label}.fuzz_frames: fuzz frames are CAN frames (sim.bus = 'can')")
    out["fuzz_start_s"] = f.number("fuzz_start_s", 1.0, lo=0.0)
    return out


def _fault_tables(s: Section) -> tuple:
    """``[[sim.fault]]``: an array of tables (each checked by ``firmware_sim.faults.faults_from_tables``)."""
    tables = s.raw("fault", [])
    if not isinstance(tables, list) or not all(isinstance(t, dict) for t in tables):
        raise ConfigError(f"{s.label}: sim.fault must be an array of tables ([[sim.fault]]), got {tables!r}")
    return tuple(tables)


def _root(path: str | Path, tables: set[str]) -> Section:
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"node config file {str(p)!r} does not exist")
    root = Section(parse_toml(str(p), p.read_text()), "", str(p))
    root.check_keys(tables)
    return root


def load_control_config(path: str | Path) -> ControlNodeConfig:
    """Read and validate a control-node file (module docstring).

    Raises
    ------
    ConfigError
        Naming the file, the dotted key and the offending value.
    """
    root = _root(path, _TABLES_CONTROL)
    c = root.section("control", required=False)
    c.check_keys({"controller", "adaptation_sign", "scenario", "reference", "estimator", "rate_hz", "arm_on_start",
                  "operator", "input_timeout_periods", "sensor_max_age_s"})
    if c.has("operator") and c.string("operator") and c.boolean("arm_on_start", False):
        raise ConfigError(f"{root.label}: control.arm_on_start = true with control.operator = "
                          f"{c.string('operator')!r}: with an operator in the loop only an operator request arms")
    rec = root.section("recorder", required=False)
    rec.check_keys({"path", "flush_period_s", "fsync", "on_error"})
    out = root.section("outputs", required=False)
    out.check_keys({"timeseries", "summary"})
    return ControlNodeConfig(
        label=root.label,
        node=NodeSection.from_section(root.section("node", required=False), "control"),
        clock=ClockSection.from_section(root.section("clock", required=False), "firmware_sim"),
        zenoh=ZenohSettings.from_section(root.section("zenoh", required=False)),
        runtime=RuntimeSection.from_section(root.section("runtime", required=False)),
        controller=_choice(c, "controller", "asmc", CONTROLLERS),
        adaptation_sign=_choice(c, "adaptation_sign", "corrected", ("corrected", "paper")),
        scenario=_choice(c, "scenario", "point-to-point", SCENARIOS),
        reference=_choice(c, "reference", REFERENCE_FORMS[0], REFERENCE_FORMS),
        estimator=c.string("estimator", "ekf"),
        rate_hz=c.number("rate_hz", lo=1.0) if c.has("rate_hz") else None,
        arm_on_start=c.boolean("arm_on_start", False),
        operator=c.string("operator", "") if c.has("operator") else "",
        input_timeout_periods=c.number("input_timeout_periods", 2.5, lo=1.0),
        sensor_max_age_s=c.number("sensor_max_age_s", 0.1, lo=0.0, strict_lo=True),
        recorder_path=_path(rec, "path"),
        flush_period_s=rec.number("flush_period_s", 0.5, lo=0.0, hi=1.0, strict_lo=True),
        fsync=rec.boolean("fsync", False),
        recorder_on_error=_choice(rec, "on_error", "continue", ("continue", "stop")),
        timeseries_path=_path(out, "timeseries"),
        summary_path=_path(out, "summary"),
        thruster_node=_driver_name(root) if root.has("bus") and not _in_process(root) else "",
        bus=bus_table(root)[0] if root.has("bus") and _in_process(root) else None,
    )


_DRIVER_KEYS = {"name", "in_process", "command_timeout_s", "poll_period_s", "neutral_period_s", "start_timeout_s",
                "zenoh", "runtime", "outputs"}


def _in_process(root: Section) -> bool:
    """``[driver] in_process``: the control node drives the bus itself (the one-process vehicle)."""
    return root.section("driver", required=False).boolean("in_process", False)


def _node_name(root: Section, table: str, allowed: set[str], default: str) -> str:
    """``[<table>] name``, checked as a liveliness-token segment, after the table's keys are checked."""
    d = root.section(table, required=False)
    d.check_keys(allowed)
    name = d.string("name", default)
    try:
        keys.alive("x", name)
    except ValueError as exc:
        raise ConfigError(f"{root.label}: [{table}] {exc}") from None
    return name


def _driver_name(root: Section) -> str:
    return _node_name(root, "driver", _DRIVER_KEYS, "driver")


def bus_table(root: Section) -> tuple[dict, str]:
    """The ``[bus]`` table of a runtime file, following ``config = NAME_OR_PATH``; (table, label)."""
    b = root.section("bus")
    if b.has("config"):
        if set(b.data) != {"config"}:
            raise ConfigError(f"{root.label}: [bus] config = ... names a bus file; put no other key beside it")
        name = b.string("config")
        table, label = load_bus_table(b.file("config") if name.endswith(".toml") else name)
        return dict(table), label
    if not b.has("kind"):
        raise ConfigError(f"{root.label}: [bus] needs config = NAME_OR_PATH or kind = \"can\" | \"mavlink\"")
    return dict(b.data), root.label


def _peer_zenoh(root: Section, d: Section, table: str, name: str) -> ZenohSettings:
    """``[<table>.zenoh]``, or a client of the control node's listen endpoints whose credentials
    file is ``<name>.toml`` beside the control node's access file."""
    if d.has("zenoh"):
        return ZenohSettings.from_section(d.section("zenoh"))
    hub = ZenohSettings.from_section(root.section("zenoh", required=False))
    listen = [e for e in (hub.listen or ()) if not e.endswith(":0")]
    if not listen:
        raise ConfigError(f"{root.label}: [{table}.zenoh] is needed: [zenoh] lists no fixed listen endpoint of "
                          "the control node to connect to")
    folder = hub.access or hub.credentials  # the deployment's credentials folder
    credentials = str(Path(folder).with_name(f"{name}.toml")) if folder else None
    return ZenohSettings(mode="client", listen=(), connect=tuple(listen), loopback_only=hub.loopback_only,
                         credentials=credentials)


def load_driver_config(path: str | Path) -> DriverNodeConfig:
    """Read and validate the driver node's part of a runtime file (module docstring).

    Raises
    ------
    ConfigError
        Naming the file, the dotted key and the offending value.
    """
    root = _root(path, _TABLES_CONTROL)
    name = _driver_name(root)
    d = root.section("driver", required=False)
    if _in_process(root):
        raise ConfigError(f"{root.label}: driver.in_process = true: the control node drives this bus itself; "
                          "no driver node runs beside it")
    bus, bus_label = bus_table(root)
    node = NodeSection.from_section(root.section("node", required=False), "control")
    control_name = node.name
    out = d.section("outputs", required=False)
    out.check_keys({"summary"})
    ctl = root.section("control", required=False)
    return DriverNodeConfig(
        label=root.label,
        node=NodeSection(node.vehicle_id, node.vehicle, name, node.duration_s),
        bus=bus,
        bus_label=bus_label,
        zenoh=_peer_zenoh(root, d, "driver", name),
        runtime=RuntimeSection.from_section(d.section("runtime", required=False)),
        control_node=control_name,
        command_timeout_s=d.number("command_timeout_s", 0.1, lo=0.0, strict_lo=True),
        poll_period_s=d.number("poll_period_s", 0.002, lo=0.0, hi=0.1, strict_lo=True),
        neutral_period_s=d.number("neutral_period_s", 0.02, lo=0.0, hi=1.0, strict_lo=True),
        start_timeout_s=d.number("start_timeout_s", 60.0, lo=0.0, strict_lo=True),
        summary_path=_path(out, "summary"),
        lockstep=ClockSection.from_section(root.section("clock", required=False), "firmware_sim").lockstep,
        rate_hz=ctl.number("rate_hz", lo=1.0) if ctl.has("rate_hz") else None,
    )


_LINK_KEYS = {"name", "url", "poll_period_s", "start_timeout_s", "zenoh", "runtime", "outputs"}


def load_link_config(path: str | Path) -> LinkNodeConfig:
    """Read and validate the operator-link node's part of a runtime file (module docstring).

    Raises
    ------
    ConfigError
        Naming the file, the dotted key and the offending value; also when ``control.operator``
        names no operator config (nothing would answer the link's requests).
    """
    root = _root(path, _TABLES_CONTROL)
    name = _node_name(root, "link", _LINK_KEYS, "link")
    d = root.section("link", required=False)
    c = root.section("control", required=False)
    operator = c.string("operator", "") if c.has("operator") else ""
    if not operator:
        raise ConfigError(f"{root.label}: the operator link needs control.operator, the operator config whose "
                          "mode machine answers its requests")
    node = NodeSection.from_section(root.section("node", required=False), "control")
    out = d.section("outputs", required=False)
    out.check_keys({"summary", "tlog"})
    return LinkNodeConfig(
        label=root.label,
        node=NodeSection(node.vehicle_id, node.vehicle, name, node.duration_s),
        operator=operator,
        url=d.string("url", ""),
        zenoh=_peer_zenoh(root, d, "link", name),
        runtime=RuntimeSection.from_section(d.section("runtime", required=False)),
        control_node=node.name,
        poll_period_s=d.number("poll_period_s", 0.01, lo=0.0, hi=0.1, strict_lo=True),
        start_timeout_s=d.number("start_timeout_s", 60.0, lo=0.0, strict_lo=True),
        summary_path=_path(out, "summary"),
        tlog_path=_path(out, "tlog"),
    )


def load_simulator_config(path: str | Path) -> SimulatorNodeConfig:
    """Read and validate a simulated-vehicle file (module docstring).

    Raises
    ------
    ConfigError
        Naming the file, the dotted key and the offending value.
    """
    root = _root(path, _TABLES_SIM)
    clock = root.section("clock", required=False)
    for k in ("trigger", "trigger_timeout_s", "trigger_window_s"):
        if clock.has(k):
            raise ConfigError(f"{root.label}: clock.{k} is a control-node setting (the simulator ticks at its "
                              "deadlines and publishes the samples)")
    s = root.section("sim", required=False)
    s.check_keys({"conditions", "seed", "disturbance", "sensors", "rate_hz", "esc_timeout_s", "max_catchup_periods",
              "bus", "bus_link", "bus_port", "can_log", "faults", "fault", "operator_script"})
    bus = _choice(s, "bus", "", ("", "can", "mavlink"))
    if bus == "can" and _path(s, "bus_link") is None:
        raise ConfigError(f"{root.label}: sim.bus = 'can' needs sim.bus_link, the path the slcan pty is linked at")
    port = s.raw("bus_port", 0)
    if bus == "mavlink" and (isinstance(port, bool) or not isinstance(port, int) or not 1 <= port <= 65535):
        raise ConfigError(f"{root.label}: sim.bus = 'mavlink' needs sim.bus_port, a UDP port 1..65535, got {port!r}")
    out = root.section("outputs", required=False)
    out.check_keys({"trace", "summary"})
    seed = s.integer("seed", 0, lo=0)
    return SimulatorNodeConfig(
        label=root.label,
        node=NodeSection.from_section(root.section("node", required=False), "firmware_sim"),
        clock=ClockSection.from_section(root.section("clock", required=False), "control"),
        zenoh=ZenohSettings.from_section(root.section("zenoh", required=False)),
        runtime=RuntimeSection.from_section(root.section("runtime", required=False)),
        conditions=s.string("conditions", "paper"),
        seed=seed,
        disturbance=s.boolean("disturbance", True),
        sensors=s.boolean("sensors", False),
        rate_hz=s.number("rate_hz", lo=1.0) if s.has("rate_hz") else None,
        esc_timeout_s=s.number("esc_timeout_s", 0.25, lo=0.0, strict_lo=True),
        max_catchup_periods=int(s.number("max_catchup_periods", 20, lo=0.0, hi=10000.0)),
        bus=bus,
        bus_link=_path(s, "bus_link"),
        bus_port=int(port) if bus == "mavlink" else 0,
        can_log=_path(s, "can_log"),
        trace_path=_path(out, "trace"),
        summary_path=_path(out, "summary"),
        faults=_faults(s, bus),
        fault=_fault_tables(s),
        operator_script=s.boolean("operator_script", False),
    )
