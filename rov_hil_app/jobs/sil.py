"""``rov-hil sil``: the loop test — the control node and the simulated vehicle as two processes on Zenoh.

The launcher writes one node config per process into the output folder (``control.toml``,
``firmware_sim.toml``: the exact setup of the run, to re-run by hand with ``rov-hil run`` /
``rov-hil firmware-sim``), starts ``python -m rov_hil_app run`` (the Zenoh hub, listening on a free
``tcp/127.0.0.1`` port) and ``python -m rov_hil_app firmware-sim`` (connecting to it), multicast
scouting off, and waits for both, bounded. The processes talk only over Zenoh.

* **Lockstep** (default): the simulator publishes the sensors and ``sim/clock`` of tick ``k`` and
  integrates only after the control node's command for ``k``; the run is deterministic and its
  ``timeseries.csv`` equals ``rov-hil sim`` with the same options. With ``--bus`` the driver node is
  the third process and the bus carries the ticks: the simulated devices close each tick's frames
  with their time master's sync, which the driver node publishes as ``sim/clock``
  (:mod:`firmware_sim.bus_link`, :mod:`drivers.node`).
* **Real time** (``--realtime``): both run on wall clocks with one epoch (``t = 0`` at the same
  instant: the launcher sends ``start <epoch_ns>`` once both printed ``ready``); the control node
  starts each tick when the IMU sample due at its deadline has arrived (``--trigger``, at most
  ``--trigger-timeout`` after the deadline; :mod:`rov_hil.runtime.trigger`), as a flight controller's
  rate loop runs on its gyro samples: the simulator publishes within about 0.5 ms of its deadline and
  Zenoh needs about 0.3 ms more at p99 on loopback, so a fixed phase (``--trigger none``, 1.5 ms by
  default) waits for the worst case every period. Both end each sleep with a short busy-wait
  (``--spin``); the simulated ESCs apply their command timeout.

Outputs, as ``rov-hil sim`` writes them: ``timeseries.csv`` (written by the control node; the true
state comes from ``sim/truth``), ``summary.json`` (metrics and acceptance from the same functions,
plus the loop statistics, latencies, drop counts and the flight log path) and the figures; also
``flight.mcap`` (the control node's flight log, with or without ``--bus``: log times on the wall
clock, Foxglove's frame tree and log beside the project's channels, :mod:`rov_hil.runtime.recorder`),
the nodes' own summaries, the simulator's per-tick trace and each process's stderr log. With
``--foxglove [HOST:]PORT`` the control node also serves its messages live to Foxglove
(:mod:`rov_hil.runtime.live_view`), best with ``--realtime``.

Children are started with ``subprocess`` (with one BLAS thread each, :data:`CHILD_ENV`); every wait
is bounded and every child still running at the end (or on any error) is stopped by its pid —
SIGTERM, then SIGKILL — and reaped.
"""

from __future__ import annotations

import json
import math
import os
import select
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rov_hil.errors import ConfigError
from rov_hil_app.jobs.cpu_load import CpuLoad
from rov_hil_app.jobs.driver import LINGER_S as DRIVER_LINGER_S
from rov_hil_app.jobs.scenario_options import ScenarioOptions
from rov_hil_app.report.text import acceptance_lines, ms
from rov_hil_app.progress import Progress

START_TIMEOUT = 60.0  # [s] children: wait for the other side at most this long
#: [s] real time without a trigger: the control node ticks this long after the simulator, so that the
#: samples of a period are in its mailbox (they arrive within about 1 ms of the simulator's deadline).
FIXED_PHASE = 0.0015
DEFAULT_SPIN = 0.0003  # [s] real time: busy-wait the end of each sleep (at most 10 % of the period: resolved_spin)
STOP_GRACE = 3.0  # [s] after SIGTERM, before SIGKILL
FAILURE_GRACE = 2.0  # [s] after a child failed: the others may still end by themselves, then they are stopped
STOP_ORDER = ("link", "control", "driver", "firmware_sim")
#: Environment of the children: one BLAS thread. The estimator's matrices are small (15 × 15); a
#: second OpenBLAS thread only busy-waits between products (measured: ~90 % of a core in the control
#: node, which then starved the simulator on a two-core host). Read by OpenBLAS when numpy loads.
CHILD_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def process_cpus(pin: bool) -> tuple[list[int], list[int]]:
    """CPUs for the control node and the simulator: one each (the last two this process may use), or
    none when ``pin`` is off or fewer than two CPUs are available.

    The two processes stand for two machines (the vehicle computer, the vehicle's hardware); on a
    small host the simulator's integration, right after it published a period's samples, otherwise
    competes with the control node's tick for a CPU (measured on two cores: lateness p99 0.05 ms
    pinned, about 0.5 ms not pinned).
    """
    cpus = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    if not pin or len(cpus) < 2:
        return [], []
    return [cpus[-1]], [cpus[-2]]


class SilError(RuntimeError):
    """A child process failed, or did not finish in time; ``code`` is the exit code of ``rov-hil sil``.

    A child that refused its input (exit code 2: a bad config, a port that is taken) makes it 2 as
    well, since the cause is the user's to fix, not the stack's.
    """

    def __init__(self, message: str, code: int = 1):
        super().__init__(message)
        self.code = code


def _config_ref(name: str) -> str:
    """A config as a node's file names it: a packaged name as given, a file (it has a suffix) by its
    absolute path, since the nodes run from another folder."""
    return name if not Path(name).suffix else str(Path(name).resolve())


@dataclass
class SilOptions(ScenarioOptions):
    """Options of one loop test (the CLI flags of ``rov-hil sil``); with the estimator "truth" the
    control node reads sim/truth."""

    realtime: bool = False
    vehicle_id: str = "rov1"
    esc_timeout: float = 0.25  # [s] above the 100 ms stalls a busy host can inflict on the control node
    trigger: str = "auto"  # real time: channel releasing each control tick; auto = imu (truth without sensors); none
    trigger_timeout: float | None = None  # [s] real time: a triggered tick runs at its deadline plus this at the
    #                                       latest (None: 1.5 ms, at most 30 % of the period)
    phase: float | None = None  # [s] real time: control deadlines this long after the simulator's (None: 0 with a
    #                             trigger, 1.5 ms without)
    spin: float | None = None  # [s] real time: busy-wait the end of each sleep (both processes; None: 0.3 ms, at
    #                            most 10 % of the period)
    gil_switch_interval: float = 0.0005  # [s] as the vehicle's config; 0 = the interpreter's default
    pin: bool = True  # one CPU per process (control node, simulator) when the host has two or more
    fifo_priority: int | None = 50  # real time: SCHED_FIFO of both loop threads (Zenoh's threads 5 above, the
    #                                  flight recorder 10 below) and mlockall, where permitted; None = normal
    timeout: float | None = None  # [s] bound of the whole run; None = from the duration
    gcs: str | None = None  # pymavlink connection string of the operator link (real time only)
    operator: str = "default"  # operator config with a GCS in the loop
    bus: str | None = None  # "can" | "mavlink": the driver node in the loop, the simulated devices on the bus
    bus_config: str | None = None  # [bus] file of the driver (default sim_slcan_pty / sim_mavlink_udp); channel replaced
    can_log: str | None = None  # candump log of the simulated CAN bus
    driver_command_timeout: float = 0.1  # [s] the driver node goes neutral when the newest command is older
    one_process: bool = False  # with bus, real time: no driver node, the control node drives the bus itself
    bus_faults: dict = field(default_factory=dict)  # with bus: the simulator's [sim.faults] (rov_hil.runtime.node_config)
    foxglove: str | None = None  # [HOST:]PORT of the control node's Foxglove live view (rov_hil.runtime.live_view)
    operator_script: bool = False  # the simulator plays a connected GCS (firmware_sim.operator_script); also
    #                                turned on by a fault needing it (gcs_loss, pilot_input_loss; leak without gcs)

    def uses_operator_script(self) -> bool:
        """Whether the simulator plays the scripted operator: asked for, or needed by a fault (one acting
        on it; a leak without a ground station)."""
        from firmware_sim.faults import needs_operator_script  # noqa: PLC0415

        return self.operator_script or needs_operator_script(self.faults, operator_link=bool(self.gcs))

    def node_kills(self) -> list:
        """The run's node-kill faults, by onset (``SilLauncher.kill_on_schedule``)."""
        from firmware_sim.faults import as_faults  # noqa: PLC0415

        return sorted((f for f in as_faults(self.faults) if f.kind == "node_kill"), key=lambda f: f.onset_s)

    def check(self) -> None:
        """Refuse combinations that cannot run (:class:`ConfigError`, one line)."""
        from firmware_sim.faults import check_faults_for, check_node_kill  # noqa: PLC0415

        check_faults_for(self.faults, self.bus, realtime=self.realtime)
        if self.uses_operator_script() and self.gcs:
            raise ConfigError("the scripted operator (--operator-script, or a fault acting on it) and --gcs "
                              "cannot both be the operator: use one")
        for f in self.node_kills():
            check_node_kill(f, realtime=self.realtime, bus=self.bus, one_process=self.one_process,
                            gcs=bool(self.gcs))
        if self.realtime and self.spin is not None:  # what the nodes would refuse at their start
            from rov_hil.runtime.clock import check_spin  # noqa: PLC0415

            try:
                check_spin(self.spin, 1.0 / self.resolved_rate(), name="--spin")
            except ValueError as exc:
                raise ConfigError(str(exc)) from None

    def resolved_rate(self) -> float:
        """[Hz] the control rate: as given, else the vehicle's."""
        from rov_hil.config import load_vehicle  # noqa: PLC0415

        return float(self.rate_hz or load_vehicle(self.vehicle_path()).control_rate_hz)

    def vehicle_path(self) -> str:
        """The vehicle as the nodes' configs name it: a packaged name, or a TOML file's absolute path."""
        return _config_ref(self.vehicle)

    def resolved_trigger(self) -> str:
        """The control node's trigger channel in real time ("" = ticks at its deadlines)."""
        if not self.realtime or self.trigger == "none":
            return ""
        if self.trigger == "auto":
            if self.bus and self.one_process:  # the samples come from the bus read inside the tick
                return "truth" if self.estimator == "truth" else ""
            return "truth" if self.estimator == "truth" else "imu"
        return self.trigger

    def resolved_trigger_timeout(self, rate_hz: float) -> float:
        """[s] the trigger's bound: as given, else 1.5 ms but at most 30 % of the period."""
        if self.trigger_timeout is not None:
            return float(self.trigger_timeout)
        return min(FIXED_PHASE, 0.3 / float(rate_hz))

    def resolved_spin(self, rate_hz: float) -> float:
        """[s] the busy-wait at the end of each sleep: as given, else 0.3 ms but at most 10 % of the
        period (at 1 kHz, 0.3 ms left the control node's CPU too little for its other real-time
        threads: docs/deployment.md)."""
        from rov_hil.runtime.clock import MAX_SPIN_SHARE  # noqa: PLC0415

        if self.spin is not None:
            return float(self.spin)
        return min(DEFAULT_SPIN, 0.5 * MAX_SPIN_SHARE / float(rate_hz))

    def resolved_phase(self) -> float:
        """[s] the control node's deadlines behind the simulator's (real time)."""
        if not self.realtime:
            return 0.0
        if self.phase is not None:
            return float(self.phase)
        return 0.0 if self.resolved_trigger() else FIXED_PHASE


def _toml(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    if isinstance(v, dict):  # an inline table (an element of an array of tables)
        return "{" + ", ".join(f"{k} = {_toml(x)}" for k, x in v.items()) + "}"
    return json.dumps(str(v))  # a TOML basic string


def _table_lines(name: str, table: dict) -> list[str]:
    """``[name]`` with its keys, then its sub-tables (dict values) as ``[name.key]``."""
    lines = [f"\n[{name}]"] + [f"{k} = {_toml(v)}" for k, v in table.items() if not isinstance(v, dict)]
    for k, v in table.items():
        if isinstance(v, dict):
            lines += _table_lines(f"{name}.{k}", v)
    return lines


def _write_toml(path: Path, tables: dict) -> None:
    lines = ["# written by rov-hil sil"]
    for name, table in tables.items():
        lines += _table_lines(name, table)
    path.write_text("\n".join(lines) + "\n")


def _check_sensor_node_ids(bus: dict, label: str) -> None:
    """The ``[bus.can]`` table must be valid and name the simulated sensors' node ids: the driver
    drops every sensor frame from another node, so a mismatch would run the loop blind."""
    from drivers.can.config import SENSOR_NODE_KEYS, CanBusConfig  # noqa: PLC0415
    from firmware_sim.bus.can_vehicle import SENSOR_NODE_IDS  # noqa: PLC0415

    cfg = CanBusConfig.from_table(bus, label)
    for key, name in SENSOR_NODE_KEYS.items():
        if getattr(cfg, name) != SENSOR_NODE_IDS[name]:
            raise ConfigError(f"{label}: bus.can.{key}.node_id = {getattr(cfg, name)}, but the simulated "
                              f"{key} node is {SENSOR_NODE_IDS[name]}")


class Child:
    """One child process: started, its stdout lines read with a bound, stopped by pid, reaped."""

    def __init__(self, name: str, argv: list[str], log: Path):
        self.name = name
        self._log = open(log, "wb")  # noqa: SIM115 - closed in reap()
        try:
            self.proc = subprocess.Popen(argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._log,
                                         env={**os.environ, **CHILD_ENV})
        except BaseException:
            self._log.close()
            raise
        self._buf = b""
        self.lines: list[str] = []

    @property
    def pid(self) -> int:
        return self.proc.pid

    def _read_some(self, timeout: float) -> bool:
        assert self.proc.stdout is not None  # started with stdout=PIPE
        fd = self.proc.stdout.fileno()
        ready, _, _ = select.select([fd], [], [], max(0.0, timeout))
        if not ready:
            return True
        chunk = os.read(fd, 65536)
        if not chunk:
            return False
        self._buf += chunk
        *done, self._buf = self._buf.split(b"\n")
        self.lines += [d.decode(errors="replace") for d in done]
        return True

    def wait_line(self, prefix: str, deadline: float) -> str:
        """The first stdout line starting with ``prefix``, waiting until ``deadline`` (monotonic)."""
        seen = 0
        while True:
            for line in self.lines[seen:]:
                if line.startswith(prefix):
                    return line
            seen = len(self.lines)
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise SilError(f"{self.name} printed no '{prefix}' line in time (see {self._log.name})")
            if not self._read_some(min(remaining, 0.2)) and self.proc.poll() is not None:
                code = self.proc.returncode
                if code == 2:  # the child's own one-line refusal of its input
                    self._log.flush()
                    last = Path(self._log.name).read_text(errors="replace").strip().splitlines()[-1:]
                    raise SilError(f"{self.name}: {''.join(last)} (see {self._log.name})", code=2)
                raise SilError(f"{self.name} exited with code {code} before '{prefix}' (see {self._log.name})")

    def send(self, line: str) -> None:
        assert self.proc.stdin is not None  # started with stdin=PIPE
        self.proc.stdin.write((line + "\n").encode())
        self.proc.stdin.flush()

    def wait(self, deadline: float) -> int | None:
        """Wait for the exit until ``deadline`` (monotonic); returns the code or None if still running."""
        try:
            return self.proc.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            return None

    def stop(self) -> None:
        """SIGTERM by pid, SIGKILL after a grace period if needed."""
        if self.proc.poll() is None:
            os.kill(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(timeout=STOP_GRACE)
            except subprocess.TimeoutExpired:
                os.kill(self.proc.pid, signal.SIGKILL)

    def reap(self) -> None:
        """Kill by pid if still running, wait, read the rest of stdout, close the pipes and the log (once)."""
        if self._log.closed:
            return
        if self.proc.poll() is None:
            os.kill(self.proc.pid, signal.SIGKILL)
        self.proc.wait(timeout=10)
        assert self.proc.stdout is not None  # started with stdout=PIPE
        fd = self.proc.stdout.fileno()
        while True:  # the child has exited: read to end of file
            chunk = os.read(fd, 65536)
            if not chunk:
                break
            self._buf += chunk
        *done, self._buf = self._buf.split(b"\n")
        self.lines += [d.decode(errors="replace") for d in done]
        if self._buf:
            self.lines.append(self._buf.decode(errors="replace"))
            self._buf = b""
        for pipe in (self.proc.stdin, self.proc.stdout):
            if pipe is not None and not pipe.closed:
                try:
                    pipe.close()
                except BrokenPipeError:
                    pass
        self._log.close()


@dataclass
class SilPaths:
    """Files of one loop test in its output folder."""

    out: Path

    @property
    def control_config(self) -> Path:
        return self.out / "control.toml"

    @property
    def sim_config(self) -> Path:
        return self.out / "firmware_sim.toml"

    @property
    def flight_log(self) -> Path:
        return self.out / "flight.mcap"

    @property
    def timeseries(self) -> Path:
        return self.out / "timeseries.csv"

    @property
    def control_summary(self) -> Path:
        return self.out / "control_summary.json"

    @property
    def sim_summary(self) -> Path:
        return self.out / "firmware_sim_summary.json"

    @property
    def sim_trace(self) -> Path:
        return self.out / "firmware_sim_trace.csv"

    @property
    def driver_summary(self) -> Path:
        return self.out / "driver_summary.json"

    @property
    def link_summary(self) -> Path:
        return self.out / "link_summary.json"

    @property
    def link_tlog(self) -> Path:
        """The operator link's MAVLink traffic, both ways (``.tlog``, as MAVProxy writes)."""
        return self.out / "link.tlog"

    @property
    def credentials(self) -> Path:
        """The run's throwaway Zenoh credentials (``rov_hil.runtime.zenoh_access``)."""
        return self.out / "credentials"

    @property
    def can_link(self) -> Path:
        return self.out / "sim-can0"

    def log(self, name: str) -> Path:
        return self.out / f"{name}.log"


@dataclass
class SilLauncher:
    """Start, watch and stop the two processes of one loop test.

    ``start()`` → (optionally: kill a child by pid to test failures) → ``wait()`` → ``reap()``; use
    it as a context manager so that ``reap()`` always runs. :func:`run_sil` does all of it.
    """

    opts: SilOptions
    out: Path
    python: str = sys.executable
    children: dict = field(default_factory=dict)
    epoch_ns: int | None = None
    returncodes: dict = field(default_factory=dict)
    t_started: float = 0.0
    killed: dict = field(default_factory=dict)  # node → run time of its kill (node_kill faults, failure tests)
    stopped: list = field(default_factory=list)  # the children stopped by pid because another one failed
    load: CpuLoad = field(default_factory=CpuLoad)  # the busy workers of a cpu_overload fault (real time)
    progress: Progress | None = None  # the status line, fed by the simulator's progress lines while waiting

    def __post_init__(self):
        self.out = Path(self.out)
        self.paths = SilPaths(self.out)

    def zenoh_tables(self, port: int) -> dict:
        """``[zenoh]`` of each node of this run (control, firmware_sim, driver, link): the hub listens on
        ``port`` with the run's access list, the others are its clients; each authenticates with its
        own throwaway credentials from :attr:`SilPaths.credentials` (made by :meth:`start`).

        The control node is the hub, as on the vehicle; the one-process vehicle's control node starts
        only once the simulator's bus exists, so there the simulator is the hub.
        """
        from rov_hil.runtime.zenoh_session import loopback_endpoint  # noqa: PLC0415

        creds = self.paths.credentials.resolve()
        hub = "firmware_sim" if self.opts.bus and self.opts.one_process else "control"
        ep = [loopback_endpoint(port)]
        out = {}
        for name in ("control", "firmware_sim", "driver", "link"):
            t = ({"listen": ep, "connect": [], "access": str(creds / "access.json")} if name == hub
                 else {"mode": "client", "connect": ep, "credentials": str(creds / f"{name}.toml")})
            out[name] = {**t, "multicast_scouting": False}
        return out

    def write_configs(self) -> None:
        """The node configs of this run (a free loopback port for the hub)."""
        from rov_hil.runtime.zenoh_session import free_loopback_port  # noqa: PLC0415

        o, p = self.opts, self.paths
        vehicle = o.vehicle_path()
        conditions = _config_ref(o.conditions)
        rate = o.resolved_rate()
        port = free_loopback_port()
        mode = "wall" if o.realtime else "lockstep"
        node: dict[str, Any] = {"vehicle_id": o.vehicle_id, "vehicle": vehicle, "duration_s": o.resolved_duration()}
        runtime = {"gil_switch_interval_s": o.gil_switch_interval}
        control_cpus, sim_cpus = process_cpus(o.pin)
        realtime, process_rt = {}, {}
        if o.realtime and o.fifo_priority is not None:  # lockstep has no deadlines to protect
            realtime = {"fifo_priority": o.fifo_priority, "lock_memory": True}
            # Zenoh's I/O threads above the loops (a sample or a command never waits for a tick to
            # end), the flight recorder below them (a log flush never delays a tick)
            process_rt = {"process_fifo_priority": min(99, o.fifo_priority + 5),
                          **({"recorder_fifo_priority": o.fifo_priority - 10} if o.fifo_priority > 10 else {})}
        zenoh = self.zenoh_tables(port)
        bus_tables, sim_bus = self._bus_tables(runtime, process_rt, zenoh["driver"])
        _write_toml(p.control_config, {
            "node": {**node, "name": "control"},
            "control": {"controller": o.controller, "adaptation_sign": o.adaptation_sign, "scenario": o.scenario,
                        "reference": o.reference, "estimator": o.estimator, "rate_hz": rate,
                        # with a ground station (or the scripted one) in the loop only the operator arms
                        **({"operator": o.operator, "arm_on_start": False} if o.gcs or o.uses_operator_script()
                           else {"arm_on_start": True})},
            "clock": {"mode": mode, "phase_s": o.resolved_phase(), "spin_s": o.resolved_spin(rate),
                      **({"trigger": o.resolved_trigger(), "trigger_timeout_s": o.resolved_trigger_timeout(rate)}
                         if o.resolved_trigger() else {}),
                      "start_timeout_s": START_TIMEOUT, "lockstep_timeout_s": 10.0,
                      "stop_when_gone": "" if o.realtime else "firmware_sim"},
            "zenoh": zenoh["control"],
            "recorder": {"path": str(p.flight_log.resolve()), "flush_period_s": 0.5},
            "outputs": {"timeseries": str(p.timeseries.resolve()), "summary": str(p.control_summary.resolve())},
            "runtime": {**runtime, "process_cpus": control_cpus, **process_rt},
            **({"runtime.realtime": realtime} if realtime else {}),
            **bus_tables,
            **self._link_table(runtime, zenoh["link"]),
        })
        sim_node = dict(node)
        if o.bus:  # the devices outlive the driver node, which outlives the control node (neutral last)
            sim_node["duration_s"] = node["duration_s"] + DRIVER_LINGER_S + 0.5
        _write_toml(p.sim_config, {
            "node": {**sim_node, "name": "firmware_sim"},
            "sim": {"conditions": conditions, "seed": o.seed, "disturbance": o.disturbance,
                    "sensors": o.estimator != "truth", "rate_hz": rate, "esc_timeout_s": o.esc_timeout, **sim_bus,
                    **({"fault": [f if isinstance(f, dict) else f.as_table() for f in o.faults]} if o.faults else {}),
                    **({"operator_script": True} if o.uses_operator_script() else {})},
            "clock": {"mode": mode, "spin_s": o.resolved_spin(rate), "start_timeout_s": START_TIMEOUT,
                      "lockstep_timeout_s": 10.0, "stop_when_gone": "" if o.realtime else "control"},
            "zenoh": zenoh["firmware_sim"],
            "outputs": {"trace": str(p.sim_trace.resolve()), "summary": str(p.sim_summary.resolve())},
            "runtime": {**runtime, "process_cpus": sim_cpus, **process_rt},
            **({"runtime.realtime": realtime} if realtime else {}),
        })

    def _bus_tables(self, runtime: dict, process_rt: dict, zenoh: dict) -> tuple[dict, dict]:
        """``[bus]`` and ``[driver]`` of the control node's file and the ``[sim]`` bus keys (``--bus``).

        The driver's bus file is the simulated bus's (``sim_slcan_pty`` / ``sim_mavlink_udp``) with
        its channel replaced: the pty linked in the output folder, or a free loopback UDP port.
        """
        o = self.opts
        if not o.bus:
            return {}, {}
        from rov_hil.config import load_bus_table  # noqa: PLC0415
        from rov_hil.runtime.zenoh_session import free_loopback_port  # noqa: PLC0415

        name = o.bus_config or {"can": "sim_slcan_pty", "mavlink": "sim_mavlink_udp"}[o.bus]
        bus, label = load_bus_table(name)
        if bus.get("kind") != o.bus:
            raise ConfigError(f"{label}: [bus] kind must be {o.bus!r} for --bus {o.bus}")
        if o.bus == "can":
            _check_sensor_node_ids(bus, label)
            bus["can"]["channel"] = str(self.paths.can_link.resolve())
            sim: dict[str, Any] = {"bus": "can", "bus_link": str(self.paths.can_link.resolve()),
                   **({"can_log": str(Path(o.can_log).resolve())} if o.can_log else {})}
        else:
            udp = free_loopback_port(udp=True)
            bus["mavlink"]["url"] = f"udpout:127.0.0.1:{udp}"
            sim = {"bus": "mavlink", "bus_port": udp}
        sim["faults"] = dict(o.bus_faults)  # checked by the simulator's config loader
        _, driver_cpus = process_cpus(o.pin)  # beside the simulator: the control loop keeps its CPU to itself
        driver = {"name": "driver", "in_process": o.one_process, "command_timeout_s": o.driver_command_timeout,
                  "zenoh": zenoh, "runtime": {**runtime, "process_cpus": driver_cpus, **process_rt},
                  "outputs": {"summary": str(self.paths.driver_summary.resolve())}}
        return {"bus": bus, "driver": driver}, sim

    def _link_table(self, runtime: dict, zenoh: dict) -> dict:
        """``[link]`` of the control node's file with ``--gcs``: the operator-link node beside the simulator."""
        o = self.opts
        if not o.gcs:
            return {}
        _, cpus = process_cpus(o.pin)
        return {"link": {"name": "link", "url": o.gcs, "zenoh": zenoh,
                         "runtime": {**runtime, "process_cpus": cpus},
                         "outputs": {"summary": str(self.paths.link_summary.resolve()),
                                     "tlog": str(self.paths.link_tlog.resolve())}}}

    def bound(self) -> float:
        """[s] how long the run may take from start, at most."""
        if self.opts.timeout is not None:
            return float(self.opts.timeout)
        d = self.opts.resolved_duration()
        return START_TIMEOUT + (d + 30.0 if self.opts.realtime else max(60.0, 5.0 * d))

    def start(self) -> None:
        """Write the configs and start both processes (real time: up to the common start, and the
        busy workers of a ``cpu_overload`` fault, :mod:`rov_hil_app.jobs.cpu_load`)."""
        from firmware_sim.faults import check_faults_for  # noqa: PLC0415

        faults = check_faults_for(self.opts.faults, self.opts.bus, realtime=self.opts.realtime)
        self.out.mkdir(parents=True, exist_ok=True)
        for f in (self.paths.timeseries, self.paths.control_summary, self.paths.sim_summary, self.paths.sim_trace,
                  self.paths.driver_summary, self.paths.link_summary, self.paths.link_tlog):
            f.unlink(missing_ok=True)  # never report a previous run's files
        from rov_hil.runtime.zenoh_access import write_credentials  # noqa: PLC0415

        # throwaway credentials of this run: fresh passwords, the loop test's access list (sim/* allowed)
        write_credentials(self.paths.credentials, self.opts.vehicle_id, loop_test=True, force=True)
        self.write_configs()
        self.t_started = time.monotonic()
        extra = ["--start-on-stdin"] if self.opts.realtime else []
        from rov_hil_app.logs import flags  # noqa: PLC0415

        base = [self.python, "-m", "rov_hil_app", *flags()]  # each node logs at this command's level
        control = base + ["run", "--config", str(self.paths.control_config)] + extra
        if self.opts.foxglove:
            control += ["--foxglove", self.opts.foxglove]
        one_process = bool(self.opts.bus) and self.opts.one_process
        if not one_process:
            self.children["control"] = Child("control", control, self.paths.log("control"))
        if self.opts.gcs:
            self.children["link"] = Child("link", base + ["link", "--config", str(self.paths.control_config)] + extra,
                                          self.paths.log("link"))
        lines = ["--progress-lines"] if self.progress is not None and self.progress.enabled else []
        self.children["firmware_sim"] = Child(
            "firmware_sim", base + ["firmware-sim", "--config", str(self.paths.sim_config)] + extra + lines,
            self.paths.log("firmware_sim"))
        if self.opts.bus:  # once the simulator's bus exists: the driver (or the control node) opens it
            self._wait_for_bus(time.monotonic() + START_TIMEOUT)
            if one_process:
                self.children["control"] = Child("control", control, self.paths.log("control"))
            else:
                self.children["driver"] = Child("driver", base + ["driver", "--config", str(self.paths.control_config)]
                                                + extra, self.paths.log("driver"))
        if self.opts.realtime:
            deadline = time.monotonic() + START_TIMEOUT
            for c in self.children.values():
                c.wait_line("ready", deadline)
            self.epoch_ns = time.monotonic_ns() + 200_000_000  # t = 0 a little ahead: both read it first
            for c in self.children.values():
                c.send(f"start {self.epoch_ns}")
            self.load.start(faults, self.epoch_ns, self.opts.resolved_duration())

    def _wait_for_bus(self, deadline: float) -> None:
        """Until the simulated CAN bus's pty link exists (UDP needs no wait), bounded; the simulator must live.

        Not the simulator's ``ready`` line: it comes only once the control node listens, which the
        one-process vehicle's control node cannot before it has opened the bus.
        """
        sim = self.children["firmware_sim"]
        while self.opts.bus == "can" and not self.paths.can_link.exists():
            if time.monotonic() > deadline or sim.proc.poll() is not None:
                raise SilError(f"the simulated CAN bus {self.paths.can_link} did not appear "
                               f"(see {self.paths.log('firmware_sim')})")
            time.sleep(0.02)

    def run_time(self) -> float:
        """[s] now on the run's time base (real time: t = 0 at the common epoch)."""
        if self.epoch_ns is None:
            raise SilError("run_time() needs a real-time run that has started")
        return (time.monotonic_ns() - self.epoch_ns) / 1e9

    def sleep_until(self, t: float) -> None:
        """Sleep until ``t`` [s] on the run's time base (real time)."""
        time.sleep(max(0.0, t - self.run_time()))

    def kill(self, name: str, sig: int = signal.SIGKILL) -> float:
        """Send ``sig`` to the child ``name`` by pid (failure tests); returns the run time it was sent at.

        The child is listed in :attr:`killed`: its exit is the test's doing, not a failure that ends the run.
        """
        os.kill(self.children[name].pid, sig)
        t = self.run_time() if self.epoch_ns is not None else math.nan
        self.killed.setdefault(name, t)
        return t

    def kill_on_schedule(self) -> dict:
        """The ``node_kill`` faults of the run: each target killed (SIGKILL, by pid) at its onset on the
        run's wall-clock time base (real time only: :meth:`SilOptions.check`); returns and keeps
        (:attr:`killed`) node → the run time just before the signal went (the node lived until then:
        times measured from it are upper bounds, whatever the host delays this process by)."""
        for f in self.opts.node_kills():
            name = f.spec.target_names[f.index]
            if name in self.killed or self.children[name].proc.poll() is not None:
                continue
            self.sleep_until(f.onset_s)
            t_before = self.run_time()
            self.kill(name)
            self.killed[name] = t_before
        return dict(self.killed)

    def wait(self) -> dict:
        """Wait (bounded) for every child to exit; returns their exit codes (None = still running).

        A child that fails (exits non-zero, not killed on schedule) ends the wait: the others, which
        would wait for their peer up to ``START_TIMEOUT`` or the lockstep timeout, get
        ``FAILURE_GRACE`` to end by themselves and are then stopped by pid (listed in :attr:`stopped`).
        With a status line, the simulator's ``progress <t>`` lines move it while the simulator runs.
        """
        deadline = self.t_started + self.bound()
        if self.progress is not None and self.progress.enabled:
            self._follow_progress(self.children["firmware_sim"], deadline)
        while time.monotonic() < deadline and self._running():
            if self.failed() is not None:
                grace = min(deadline, time.monotonic() + FAILURE_GRACE)
                while time.monotonic() < grace and self._running():
                    time.sleep(0.05)
                for name in sorted(self._running(), key=STOP_ORDER.index):
                    self.children[name].stop()
                    self.stopped.append(name)
                break
            time.sleep(0.05)
        for name, c in self.children.items():
            self.returncodes[name] = c.proc.poll()
        return dict(self.returncodes)

    def _running(self) -> list[str]:
        return [n for n, c in self.children.items() if c.proc.poll() is None]

    def failed(self) -> str | None:
        """The first child (in stop order) that exited with an error, not killed on schedule, or None."""
        for name in sorted(self.children, key=STOP_ORDER.index):
            code = self.children[name].proc.poll()
            if code not in (None, 0) and name not in self.killed:
                return name
        return None

    def _follow_progress(self, sim: "Child", deadline: float) -> None:
        """Read the simulator's stdout until it closes (the simulator ended) or ``deadline``."""
        from rov_hil_app.jobs.run import PROGRESS  # noqa: PLC0415

        assert self.progress is not None
        seen = len(sim.lines)
        while (time.monotonic() < deadline and self.failed() is None
               and sim._read_some(min(0.25, deadline - time.monotonic()))):
            for line in sim.lines[seen:]:
                if line.startswith(PROGRESS + " "):
                    try:
                        self.progress.update(float(line.split()[1]))
                    except ValueError:
                        pass  # not a number: not a progress line
            seen = len(sim.lines)

    def reap(self) -> None:
        """Stop (by pid) whatever still runs and reap everything: the control node first (it sends
        its neutral command), then the driver node (its last bus write is neutral), the simulator last."""
        for name in sorted(self.children, key=STOP_ORDER.index):
            self.children[name].stop()
        for name, c in self.children.items():
            c.reap()
            self.returncodes[name] = c.proc.returncode
        self.load.reap()

    def __enter__(self) -> "SilLauncher":
        return self

    def __exit__(self, *exc) -> None:
        self.reap()


# --- the run --------------------------------------------------------------------------------
def run_sil(opts: SilOptions, out_dir: str | Path, progress: Progress | None = None) -> dict:
    """Run one loop test and return its ``summary.json`` content (without the figures).

    ``progress`` (when enabled) follows the simulated time the simulator reports.

    Raises
    ------
    SilError
        If a child fails or does not finish within the bound (its stderr log is named).
    """
    opts.check()
    t0 = time.perf_counter()
    with SilLauncher(opts, Path(out_dir), progress=progress) as run:
        run.start()
        run.kill_on_schedule()
        codes = run.wait()
        if any(c is None for c in codes.values()):
            late = [n for n, c in codes.items() if c is None]
            raise SilError(f"{', '.join(late)} did not finish within {run.bound():.0f} s; stopped by pid")
    bad = {n: c for n, c in run.returncodes.items() if c != 0 and n not in run.killed and n not in run.stopped}
    refused = [n for n in STOP_ORDER if bad.get(n) == 2]  # a child's one-line refusal of its input
    if refused:
        name = refused[0]
        last = run.paths.log(name).read_text(errors="replace").strip().splitlines()[-1:]
        raise SilError(f"{name}: {''.join(last)} (see {run.paths.log(name)})", code=2)
    if bad:
        logs = ", ".join(str(run.paths.log(n)) for n in bad)
        stopped = f" ({', '.join(run.stopped)} stopped after it)" if run.stopped else ""
        raise SilError(f"child process(es) failed {bad}{stopped}; see {logs}")
    return assemble_summary(opts, run, time.perf_counter() - t0)


def assemble_summary(opts: SilOptions, run: SilLauncher, wall_total: float) -> dict:
    """``summary.json`` of a finished run from the nodes' outputs."""
    from rov_hil_app.jobs.simulate import acceptance  # noqa: PLC0415
    from rov_hil_app.report.metrics import summarize  # noqa: PLC0415
    from rov_hil.runtime.timeseries import read_csv  # noqa: PLC0415

    p = run.paths
    ctl = json.loads(p.control_summary.read_text())
    sim = json.loads(p.sim_summary.read_text())
    ts = read_csv(p.timeseries)
    rate = float(ctl["rate_hz"])
    cr, sr = ctl["report"], sim["report"]
    loop = dict(cr["loop"])
    loop["deadline_miss_pct"] = 100.0 * loop["miss_ratio"]
    duration = opts.resolved_duration()
    sim_wall = float(sr["run_wall_s"])
    summary = {
        **opts.header(ctl["vehicle"]),
        "rate_hz": rate,
        "duration_s": duration,
        "ticks": int(cr["ticks"]),  # the loop's ticks (timeseries.csv has a row for each after the first sim/truth)
        "mode": "realtime" if opts.realtime else "lockstep",
        "transport": f"zenoh: {len(run.children)} processes, tcp/127.0.0.1, multicast scouting off",
        "wall_time_s": sim_wall,  # the simulator's ticks, from tick 0 to the last
        "real_time_factor": duration / sim_wall if sim_wall > 0 else math.inf,
        "wall_time_total_s": wall_total,
        "metrics": summarize(ts, 1.0 / rate),
        "counters": cr["counters"],
        "isolation": cr.get("isolation") or None,
        "loop": loop,
        "tick_busy": cr["tick_busy"],
        "latency": {
            "sensor_to_command": cr["sensor_to_command"],
            "lockstep_round_trip": sr.get("round_trip") or None,
        },
        "flight_log": str(p.flight_log),
        "flight_log_ticks": {k: cr["recorder"].get(k) for k in ("written", "dropped", "unfit", "flushes")},
        "live_view": cr["recorder"].get("live"),
        "dropped_inputs": cr["dropped_inputs"],
        "health_transitions": cr["health_transitions"],
        "thruster_health": cr["thruster_health"],
        "neutral_while_armed": cr["neutral_while_armed"],
        "timeseries_rows_before_truth": cr["timeseries_rows_before_truth"],
        "simulator": {k: sr[k] for k in ("ticks", "commands_received", "dropped_commands", "late_commands",
                                         "esc_timeout_s", "esc_stops", "catchup_steps", "time_jumps")},
        "simulator_loop": sr["loop"],
        "realtime_settings": {"control": cr.get("realtime") or None, "firmware_sim": sim.get("realtime") or None},
        "process_settings": {"control": ctl.get("process") or None, "firmware_sim": sim.get("process") or None},
        "recorder_settings": cr["recorder"].get("realtime"),
        "processes": {n: {"returncode": c, "log": str(p.log(n))} for n, c in run.returncodes.items()},
        "epoch_ns": run.epoch_ns,
        "phase_s": opts.resolved_phase(),
        "trigger": cr.get("trigger") or None,
    }
    if opts.bus:
        summary["bus"] = opts.bus
        summary["transport"] += (f"; {opts.bus} bus driven by the control node itself (one-process vehicle)"
                                 if opts.one_process else f"; {opts.bus} bus between the driver node and the simulated devices")
    if run.killed:
        summary["node_kills"] = dict(run.killed)  # node → run time [s] of its SIGKILL
    if opts.uses_operator_script():
        summary["operator_script"] = sr.get("operator_sent") or {}
    if opts.bus and not opts.one_process and "driver" not in run.killed:
        drv = json.loads(p.driver_summary.read_text())
        summary["driver"] = drv["report"]
        summary["simulator"]["devices"] = sr.get("devices") or {}
        summary["thrusters_lost_reads"] = cr.get("thrusters_lost_reads", 0)
        summary["realtime_settings"]["driver"] = None
        summary["process_settings"]["driver"] = drv.get("process") or None
    if run.load.procs:
        summary["cpu_load"] = run.load.report()
    if opts.gcs and "link" not in run.killed:
        link = json.loads(p.link_summary.read_text())
        summary["link"] = link["report"]
        summary["process_settings"]["link"] = link.get("process") or None
        summary["realtime_settings"]["link"] = None
    checks = acceptance(opts.scenario, ts, summary["metrics"])
    if opts.realtime:
        checks["deadline_misses_le_0.1pct"] = {"measured_pct": loop["deadline_miss_pct"], "bound_pct": 0.1,
                                               "pass": bool(loop["deadline_miss_pct"] <= 0.1)}
        late = loop["lateness_p99_s"]
        checks["lateness_p99_le_0.5ms"] = {"measured_ms": None if late is None else 1000.0 * late, "bound_ms": 0.5,
                                           "pass": bool(late is not None and late <= 0.5e-3)}
    summary["acceptance"] = checks
    return summary


def write_summary(summary: dict, out_dir: str | Path, plots: bool = True) -> list[str]:
    """Write ``summary.json`` and (optionally) the figures from the run's ``timeseries.csv``."""
    from rov_hil.runtime.timeseries import read_csv  # noqa: PLC0415

    from rov_hil_app.jobs.simulate import figures  # noqa: PLC0415

    out = Path(out_dir)
    files = ["timeseries.csv", "timeseries.schema.json", "summary.json", "flight.mcap"]
    if plots:
        title = f"{summary['scenario']} · {summary['controller']} · seed {summary['seed']} · sil {summary['mode']}"
        files += figures(summary, "write_figures", read_csv(out / "timeseries.csv"), out, title, summary["acceptance"])
    summary["files"] = files
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=str) + "\n")
    return files


def human_summary(s: dict) -> str:
    """A few lines for the terminal."""
    m, loop = s["metrics"], s["loop"]
    lines = [
        f"sil {s['mode']}: {s['scenario']} with {s['controller']} on {s['vehicle']} (seed {s['seed']}, "
        f"{s['duration_s']:.0f} s at {s['rate_hz']:.0f} Hz, estimator {s['estimator']}), {s['transport']}",
        f"  reached 5 cm / 1° at t = {m['time_to_reach_s']:.2f} s; peak error after 10 s "
        f"{100 * m['peak_position_error_after_10s_m']:.2f} cm; "
        f"RMS after 15 s {1000 * m['rms_position_after_15s_m']:.2f} mm",
        f"  loop: {loop['ticks']} ticks, deadline misses {loop['overruns']} ({loop['deadline_miss_pct']:.3f} %, "
        f"{loop['skipped']} skipped), lateness p50/p99 {ms(loop['lateness_p50_s'])}/{ms(loop['lateness_p99_s'])} ms, "
        f"compute p50/p99/max {ms(loop['compute_p50_s'])}/{ms(loop['compute_p99_s'])}/{ms(loop['compute_max_s'])} ms",
    ]
    e2e, rtt = s["latency"]["sensor_to_command"], s["latency"]["lockstep_round_trip"]
    if e2e and e2e.get("n"):
        lines.append(f"  sensor publication → command: p50 {ms(e2e['p50_s'])} ms, p99 {ms(e2e['p99_s'])} ms")
    if rtt:
        lines.append(f"  lockstep: sensors published → command back p50 {ms(rtt['p50_s'])} ms, "
                     f"p99 {ms(rtt['p99_s'])} ms")
    lines.append(f"  real-time factor {s['real_time_factor']:.2f}× (loop), {s['wall_time_total_s']:.1f} s wall "
                 f"in all; flight log {s['flight_log']}")
    live = s.get("live_view")
    if live:
        lines.append(f"  live view {live['url']}: {live['published']} messages published, {live['errors']} refused")
    lines += realtime_lines(s)
    lines += acceptance_lines(s["acceptance"])
    return "\n".join(lines)


def realtime_lines(s: dict) -> list[str]:
    """What each process was granted of its real-time settings, and a plain warning for what it was not."""
    from rov_hil.runtime.realtime import RtBudget  # noqa: PLC0415

    lines, refused = [], []
    for node in s["process_settings"]:
        reports = [r for r in (s["process_settings"][node], s["realtime_settings"][node],
                               s["recorder_settings"] if node == "control" else None) if r]
        granted = [a for r in reports for a in r["applied"]]
        refused += [f"{node}: {x}" for r in reports for x in r["refused"]]
        budget = next((r["rt_budget"] for r in reports if r.get("rt_budget")), None)
        if granted:
            lines.append(f"  real-time settings {node}: {', '.join(granted)}"
                         + (f" ({RtBudget(budget['runtime_us'], budget['period_us']).text()})" if budget else ""))
    if refused:
        lines.append("  WARNING real-time settings NOT granted (deadlines may be missed on a busy host): "
                     + "; ".join(refused))
    return lines


# --- CLI ------------------------------------------------------------------------------------
class _TerminateAsInterrupt:
    """SIGTERM (systemd, CI timeouts) raises KeyboardInterrupt like SIGINT, so the launcher's
    ``with`` block stops and reaps every child it started instead of leaving them running."""

    def __enter__(self):
        self._old = signal.signal(signal.SIGTERM, self._raise)
        return self

    @staticmethod
    def _raise(*_):
        signal.signal(signal.SIGTERM, signal.SIG_IGN)  # a second one must not interrupt the reaping
        raise KeyboardInterrupt

    def __exit__(self, *exc):
        signal.signal(signal.SIGTERM, self._old)


def cmd_sil(a) -> int:
    o = SilOptions(scenario=a.scenario, reference=a.reference, controller=a.controller, vehicle=a.vehicle, duration=a.duration, seed=a.seed,
                   adaptation_sign=a.adaptation_sign, estimator=a.estimator, conditions=a.conditions,
                   disturbance=not a.no_disturbance, rate_hz=a.rate, realtime=a.realtime, vehicle_id=a.vehicle_id,
                   esc_timeout=a.esc_timeout, phase=a.phase, trigger=a.trigger, trigger_timeout=a.trigger_timeout,
                   spin=a.spin, gil_switch_interval=a.gil_switch_interval,
                   fifo_priority=a.fifo_priority or None, timeout=a.timeout, gcs=a.gcs, operator=a.operator,
                   pin=not a.no_pin, bus=a.bus, bus_config=a.bus_config, can_log=a.can_log,
                   one_process=a.one_process, faults=tuple(a.fault), operator_script=a.operator_script,
                   foxglove=a.foxglove)
    if o.one_process and not o.bus:
        raise ConfigError("--one-process needs --bus can|mavlink: it puts that bus's driver into the control node")
    if o.one_process and not o.realtime:
        raise ConfigError("--one-process needs --realtime: in lockstep the driver node carries the bus's ticks")
    if o.one_process and o.trigger in ("imu", "arm", "depth"):
        raise ConfigError(f"--trigger {o.trigger} with --one-process: the control node reads its sensors from the "
                          "bus inside the tick, so a sample cannot release it (use --trigger none)")
    if o.gcs and not o.realtime:
        raise ConfigError("--gcs needs --realtime: a ground station flies in real time, not in lockstep")
    o.check()
    if o.foxglove:
        from rov_hil.runtime.live_view import parse_address  # noqa: PLC0415

        host, port = parse_address(o.foxglove)
        where = f"ws://{host}:{port}" if port else f"a free port of {host} (its URL goes to control.log)"
        print(f"rov-hil sil: the control node serves a Foxglove live view on {where} while it runs", flush=True)
    try:
        with _TerminateAsInterrupt(), Progress(f"sil {o.scenario} · {o.controller}", o.resolved_duration()) as line:
            summary = run_sil(o, a.out, progress=line)
    except KeyboardInterrupt:
        print("rov-hil sil: stopped; every node it started was stopped by its pid", file=sys.stderr)
        return 130
    except SilError as exc:
        print(f"rov-hil sil: {exc}", file=sys.stderr)
        return exc.code
    write_summary(summary, a.out, plots=not a.no_plots)
    print(human_summary(summary))
    print(f"wrote {a.out}/ (timeseries.csv, summary.json, flight.mcap{'' if a.no_plots else ', figures'})"
          + (f"; CAN log {a.can_log}" if a.can_log else ""))
    from rov_hil_app.jobs.simulate import acceptance_exit_code  # noqa: PLC0415

    return acceptance_exit_code(summary["acceptance"])


def add_parser(subparsers) -> None:
    """``rov-hil sil --scenario S [--controller C] [--seed N] [--realtime] [--duration S] --out DIR``."""
    from rov_hil_app.cli import _add_sim_args  # noqa: PLC0415 - the same flags as `rov-hil sim`
    from rov_hil_app.options import MAX_DURATION_S, number  # noqa: PLC0415

    p = subparsers.add_parser("sil", help="loop test: control node and simulated vehicle as two processes over Zenoh")
    _add_sim_args(p)
    p.add_argument("--realtime", action="store_true", help="wall clocks instead of lockstep")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--no-plots", action="store_true", help="write no figures (faster)")
    p.add_argument("--vehicle-id", default="rov1", help="key segment rov/<id>/...")
    p.add_argument("--esc-timeout", type=number(1e-3, 60.0), default=0.25,
                   help="[s] simulated ESC command timeout (default 0.25 s: above a busy host's 100 ms stalls)")
    p.add_argument("--trigger", default="auto", choices=("auto", "imu", "arm", "depth", "truth", "none"),
                   help="real time: start each control tick when its sample on this key has arrived (auto: imu, "
                        "truth with --estimator truth; none: tick at fixed deadlines)")
    p.add_argument("--trigger-timeout", type=number(1e-6, 1.0), default=None,
                   help="[s] real time: a triggered tick runs at its deadline plus this at the latest "
                        "(default 1.5 ms, at most 30 %% of the period)")
    p.add_argument("--phase", type=number(0.0, 1.0), default=None,
                   help="[s] real time: control deadlines this long after the simulator's "
                        "(default 0 with a trigger, 1.5 ms with --trigger none)")
    p.add_argument("--spin", type=number(0.0, 0.01), default=None,
                   help="[s] real time: busy-wait the end of each sleep, both processes (default 0.3 ms, at most "
                        "10 %% of the period; at most 20 %% is accepted)")
    p.add_argument("--no-pin", action="store_true",
                   help="leave both processes on every CPU (default: one CPU each when there are two or more)")
    p.add_argument("--gil-switch-interval", type=number(0.0, 1.0), default=0.0005,
                   help="[s] interpreter switch interval in both processes (default 0.5 ms, as on the vehicle; "
                        "0 = the interpreter's)")
    p.add_argument("--fifo-priority", type=number(0, 99, integer=True), default=50,
                   help="real time: SCHED_FIFO priority 1..99 of both loop threads (Zenoh's threads 5 above, "
                        "the flight recorder 10 below) and locked memory, where the system permits (reported; "
                        "default 50); 0 = normal scheduling")
    p.add_argument("--timeout", type=number(0.1, 2 * MAX_DURATION_S), default=None,
                   help="[s] bound of the whole run (default: from the duration)")
    p.add_argument("--gcs", default=None,
                   help="real time: accept a ground station on this pymavlink connection string "
                        "(e.g. udpin:127.0.0.1:14550); the vehicle then arms only on the operator's request")
    p.add_argument("--operator", default="default",
                   help="operator config (config/operator/<name>.toml) with --gcs or --operator-script")
    p.add_argument("--operator-script", action="store_true",
                   help="loop test: the simulated vehicle plays a connected ground station (GCS heartbeat 1 Hz, "
                        "centred sticks 10 Hz, arm then POSHOLD at t = 0.1 s), so the control node runs its mode "
                        "machine and failsafes; on by itself with a fault needing it (gcs_loss, "
                        "pilot_input_loss, and leak without --gcs)")
    p.add_argument("--one-process", action="store_true",
                   help="real time with --bus: no driver node; the control node drives the bus itself "
                        "([driver] in_process = true, the one-process vehicle)")
    from rov_hil_app.jobs.sil_bus import add_bus_arguments  # noqa: PLC0415
    from rov_hil_app.options import add_live_argument  # noqa: PLC0415

    add_live_argument(p)  # --foxglove [HOST:]PORT: passed on to the control node
    add_bus_arguments(p)  # --bus {can,mavlink} (default: Zenoh), --bus-config, --can-log
    p.set_defaults(func=cmd_sil)
