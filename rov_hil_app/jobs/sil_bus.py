"""``rov-hil sil --bus can|mavlink``: the real drivers in the loop against the simulated bus firmware.

Two processes, lockstep:

* the **simulator** — :mod:`firmware_sim.bus_vehicle`, started as ``python -m firmware_sim.bus_vehicle``:
  truth plant, thrusters and sensors behind the simulated device firmware (eight DroneCAN ESC nodes,
  arm-encoder, IMU and pressure nodes on an emulated slcan pty, or the MAVLink I/O board on loopback
  UDP);
* the **control side** — this process: the control core of ``rov-hil sim`` with the real driver
  (:func:`drivers.factory.make_thruster_bus`) as its hardware, through :class:`BusHardware`.

Tick ``k``: the simulator puts tick k's sensor frames on the bus and sends a TICK datagram on the
side channel (its counts of what it put on the bus, and the ground truth for the records); the
control side reads its driver until it has all of it (bounded), runs the core and writes the
command; the simulator waits until the command has arrived on the bus (bounded) and integrates.
With MAVLink the I/O board carries thrusters only and the sensor samples travel on the side channel
(protocol: :mod:`firmware_sim.bus_vehicle`). Control never sees the truth unless ``--estimator
truth`` asks for it.

The outputs are those of ``rov-hil sim`` (``timeseries.csv``, ``summary.json``, figures) plus
``summary["bus"]``: driver counters, drops and the simulator's report. ``--can-log`` writes every
frame of the simulated CAN bus in candump format, stamped with the simulation time of its tick.

``drivers`` and ``firmware_sim`` are imported where they are used, so ``rov-hil sim`` never loads them.
"""

from __future__ import annotations

import json
import os
import select
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from rov_hil.config import load_vehicle
from rov_hil.contract.messages import ThrusterStatus
from rov_hil.runtime.inputs import Inputs, add_payloads
from rov_hil.runtime.node import run_in_process
from rov_hil.runtime.timeseries import TimeseriesRecorder

BUSES = ("can", "mavlink")
DEFAULT_BUS_CONFIG = {"can": "sim_slcan_pty", "mavlink": "sim_mavlink_udp"}
SIM_MODULE = "firmware_sim.bus_vehicle"
TICK_WAIT_S = 5.0  # [s] wall-clock bound on waiting for one tick of the simulator
START_WAIT_S = 30.0  # [s] wall-clock bound on the simulator coming up
EXIT_WAIT_S = 20.0  # [s] wall-clock bound on the simulator ending after the run


class BusLoopError(RuntimeError):
    """The loop with the simulated bus could not run (simulator down, a tick never came)."""


class SimulatorEnded(BusLoopError):
    """The simulator ended the run before the control side did (it stopped waiting for commands)."""


def add_bus_arguments(parser) -> None:
    """Add ``--bus``, ``--bus-config`` and ``--can-log`` to an :mod:`argparse` parser."""
    parser.add_argument("--bus", choices=BUSES, default=None,
                        help="drivers in the loop against the simulated bus firmware: DroneCAN on an emulated "
                             "slcan pty, or the MAVLink I/O board on loopback UDP")
    parser.add_argument("--bus-config", default=None, metavar="NAME_OR_PATH",
                        help="[bus] config (config/buses/NAME.toml or a file); default sim_slcan_pty / sim_mavlink_udp")
    parser.add_argument("--can-log", default=None, metavar="FILE",
                        help="candump .log of every frame on the simulated CAN bus (--bus can)")


def _sim_module():
    import firmware_sim.bus_vehicle  # noqa: PLC0415

    return firmware_sim.bus_vehicle


class SideChannel:
    """The control side's end of the simulator's side channel (loopback UDP, see :mod:`firmware_sim.bus_vehicle`)."""

    def __init__(self):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.port = self.sock.getsockname()[1]
        self.peer = None
        self.ended = False
        self._sim = _sim_module()

    def recv(self, timeout: float) -> bytes | None:
        """One datagram, or None after ``timeout`` [s]."""
        r, _, _ = select.select([self.sock], [], [], max(0.0, timeout))
        if not r:
            return None
        data, addr = self.sock.recvfrom(65535)
        if self.peer is None:
            self.peer = addr
        if data[:4] == self._sim.END_MAGIC:
            self.ended = True
        return data

    def hello(self, timeout: float, alive) -> dict:
        """Wait for the simulator's HELLO; ``alive()`` False (the process died) stops waiting."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and alive():
            data = self.recv(0.05)
            if data is not None and data[:4] == self._sim.HELLO_MAGIC:
                return json.loads(data[4:].decode())
        raise BusLoopError(f"the simulator did not come up within {timeout} s")

    def send(self, data: bytes) -> None:
        if self.peer is not None:
            try:
                self.sock.sendto(data, self.peer)
            except (BlockingIOError, ConnectionRefusedError):
                pass

    def close(self) -> None:
        self.sock.close()


class BusHardware:
    """A thruster bus driver as the control core's hardware (``read(t, dt) -> Inputs``, ``write(t, dt, cmd)``).

    Parameters
    ----------
    driver : DroneCanDriver or MavlinkThrusterIO
        Built by :func:`drivers.factory.make_thruster_bus`, not yet configured.
    side : SideChannel
        The simulator's side channel: lockstep pacing, ground truth, and the sensors a MAVLink I/O
        board does not carry.
    tick_wait_s : float
        [s] wall-clock bound on waiting for one tick's data.
    pass_truth : bool
        Put the simulator's truth into ``Inputs.truth`` (recorders; the ``truth`` estimator).

    Notes
    -----
    ``read`` waits for the simulator's TICK datagram of the current tick, then reads the driver until
    it has taken every frame the simulator reported sending (CAN), and sorts the driver's payloads
    into ``Inputs.arm / imu / depth / thruster_status``. ``Inputs.dropped`` carries the driver's new
    drops by reason. ``mask_log`` keeps ``(t, healthy_mask)`` at every change of thruster health.
    """

    def __init__(self, driver, side: SideChannel, *, tick_wait_s: float = TICK_WAIT_S, pass_truth: bool = True):
        self.driver = driver
        self.side = side
        self.tick_wait_s = tick_wait_s
        self.pass_truth = pass_truth
        self.tick = 0
        self.late_ticks = 0  # ticks whose bus data did not all arrive in time
        self.frames_announced = 0  # CAN frames the simulator reported sending up to the latest tick
        self.late_log: list[tuple[int, int, int]] = []  # (tick, frames announced, frames read) of late ticks
        self.max_wait_s = 0.0  # [s] longest wall-clock wait for one tick
        self.mask_log: list[tuple[float, int]] = []
        self.stop_commands_at: float | None = None  # [s] fault hook: the control side stops writing
        self.simulator: subprocess.Popen | None = None  # the simulator process (waited for when hung)
        self._status: ThrusterStatus | None = None
        self._drops_before: dict = {}
        self._sim = _sim_module()
        self._is_can = hasattr(driver, "ingest")

    # --- lifecycle ------------------------------------------------------------------------------
    def configure(self) -> None:
        self.driver.configure()

    def activate(self) -> None:
        self.driver.activate()

    def deactivate(self) -> None:
        if self.stop_commands_at is not None and self.simulator is not None:
            try:  # a hung control side sends nothing more: let the simulator finish on its own first
                self.simulator.wait(timeout=EXIT_WAIT_S)
            except subprocess.TimeoutExpired:
                pass
        self.driver.deactivate()
        self.side.send(self._sim.BYE_MAGIC)

    def shutdown(self) -> None:
        self.driver.shutdown()

    # --- loop -----------------------------------------------------------------------------------
    def _tick_datagram(self, k: int, deadline: float):
        while True:
            data = self.side.recv(deadline - time.monotonic())
            if data is None:
                raise BusLoopError(f"no data of tick {k} from the simulator within {self.tick_wait_s} s")
            if self.side.ended:
                raise SimulatorEnded(f"the simulator ended before tick {k}")
            if data[:4] != self._sim.TICK_MAGIC:
                continue
            tick, t_sim, counts, payloads = self._sim.unpack_tick(data)
            if tick == k:
                return t_sim, counts, payloads
            if tick > k:
                raise BusLoopError(f"tick {tick} from the simulator while waiting for tick {k}")

    def read(self, t: float, dt: float) -> Inputs:
        """Everything of tick ``k`` (the k-th call): bus payloads, side-channel sensors and truth."""
        k = self.tick
        w0 = time.monotonic()
        deadline = w0 + self.tick_wait_s
        _, counts, side_payloads = self._tick_datagram(k, deadline)
        payloads = list(side_payloads)
        want_frames = counts[3]
        self.frames_announced = want_frames
        d = self.driver
        while True:
            for p in d.read(t):
                payloads.append(p)
            if not self._is_can or d.frames_rx >= want_frames or time.monotonic() > deadline:
                break
            time.sleep(0.0001)
        if self._is_can and d.frames_rx < want_frames:
            self.late_ticks += 1
            self.late_log.append((k, want_frames, d.frames_rx))
        self.max_wait_s = max(self.max_wait_s, time.monotonic() - w0)
        if not self.pass_truth:
            payloads = [p for p in payloads if type(p).__name__ != "SimTruth"]
        for p in payloads:
            if isinstance(p, ThrusterStatus):
                if self._status is None or p.healthy_mask != self._status.healthy_mask:
                    self.mask_log.append((t, int(p.healthy_mask)))
                self._status = p
        inputs = add_payloads(Inputs(), payloads)
        inputs.thruster_status = self._status
        drops = dict(d.drops)
        inputs.dropped = {r: n - self._drops_before.get(r, 0) for r, n in drops.items() if n != self._drops_before.get(r, 0)}
        self._drops_before = drops
        return inputs

    def write(self, t: float, dt: float, command) -> None:
        """Send the command of this tick on the bus, then wake the simulator."""
        k = self.tick
        self.tick += 1
        if self.stop_commands_at is not None and t >= self.stop_commands_at - 1e-12:
            return
        self.driver.write(t, command)
        self.side.send(self._sim.pack_cmd(k))


def _stop(proc: subprocess.Popen, timeout: float) -> int | None:
    """Wait for the simulator to end; terminate, then kill it (by its pid) if it does not."""
    try:
        return proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.terminate()
        try:
            return proc.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            return proc.wait(timeout=5.0)


def run_bus_loop(opts, bus: str, bus_config=None, can_log=None, out_dir=None, *, esc_failures=(),
                 fuzz_frames: int = 0, fuzz_per_tick: int = 20, fuzz_seed: int = 0, fuzz_start_s: float = 1.0,
                 stop_commands_at: float | None = None, command_wait_s: float = 5.0, plots: bool = True):
    """Run one scenario with the driver of ``bus`` in the loop against the simulated bus firmware.

    Parameters
    ----------
    opts : rov_hil_app.jobs.simulate.SimOptions
        Scenario, controller, vehicle, seed, estimator, conditions, rate (``faults`` are in-process
        callables and are not supported here: use ``esc_failures``).
    bus : {"can", "mavlink"}
    bus_config : str, optional
        ``[bus]`` config name or path; default ``sim_slcan_pty`` (CAN) or ``sim_mavlink_udp``. Its
        channel (pty path) or url (board address) is replaced by the simulator's.
    can_log : str or Path, optional
        candump ``.log`` of every frame on the simulated CAN bus.
    out_dir : str or Path, optional
        If given, ``timeseries.csv``, ``summary.json`` (and figures, ``plots``) are written there.
    esc_failures : sequence of (t, index)
        ESC ``index`` (0-based) loses power at simulated time ``t`` [s] (it stops reporting and driving).
    fuzz_frames, fuzz_per_tick, fuzz_seed, fuzz_start_s
        CAN: inject this many random / mutated frames on the bus, ``fuzz_per_tick`` a tick from ``fuzz_start_s``.
    stop_commands_at : float, optional
        [s] the control side stops writing commands (a hung controller); the simulator then runs on
        for one second of simulated time on the ESC command timeout and ends the run.
    command_wait_s : float
        [s] wall-clock time the simulator waits for one command before it stops waiting.

    Returns
    -------
    rov_hil_app.jobs.simulate.SimResult
        As ``rov-hil sim``; ``summary["bus"]`` has the bus counters and the simulator's report,
        ``summary["completed"]`` is False when the simulator ended the run early.

    Raises
    ------
    ValueError
        Unknown ``bus``, or ``opts.faults`` given.
    BusLoopError
        The simulator did not come up or stopped answering.
    """
    from rov_hil.runtime.assembly import build_core  # noqa: PLC0415
    from rov_hil_app.jobs.simulate import SimResult, core_spec, run_summary, write_outputs  # noqa: PLC0415

    if bus not in BUSES:
        raise ValueError(f"bus must be one of {', '.join(BUSES)}, got {bus!r}")
    if opts.faults:
        raise ValueError("opts.faults: in-process fault callables cannot reach the simulator process; "
                         "use esc_failures")
    import drivers.factory as factory  # noqa: PLC0415
    vehicle = load_vehicle(opts.vehicle)
    rate = opts.rate_hz or vehicle.control_rate_hz
    duration = opts.resolved_duration()
    n_ticks = int(round(duration * rate)) + 1
    core = build_core(core_spec(opts), vehicle)
    rec = TimeseriesRecorder(n_ticks, vehicle.thrusters.count)
    rec.set_adaptive(getattr(core.controller, "adaptive", False))

    tmp = tempfile.TemporaryDirectory(prefix="rov-hil-bus-")
    work = Path(tmp.name)
    report_path = work / "sim_report.json"
    side = SideChannel()
    cmd = [sys.executable, "-m", SIM_MODULE, "--bus", bus, "--side-port", str(side.port), "--ticks", str(n_ticks),
           "--rate-hz", repr(float(rate)), "--vehicle", str(opts.vehicle), "--conditions", str(opts.conditions),
           "--seed", str(opts.seed), "--report", str(report_path), "--command-wait-s", repr(float(command_wait_s))]
    if not opts.disturbance:
        cmd.append("--no-disturbance")
    if bus == "can":
        cmd += ["--link", str(work / "sim-can0")]
        if can_log:
            Path(can_log).resolve().parent.mkdir(parents=True, exist_ok=True)
            cmd += ["--can-log", str(Path(can_log).resolve())]
    for t_f, index in esc_failures:
        cmd += ["--esc-off", f"{int(index)}@{float(t_f)!r}"]
    if fuzz_frames:
        cmd += ["--fuzz-frames", str(int(fuzz_frames)), "--fuzz-per-tick", str(int(fuzz_per_tick)),
                "--fuzz-seed", str(int(fuzz_seed)), "--fuzz-start-s", repr(float(fuzz_start_s))]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env)
    hw = None
    completed = True
    wall = 0.0
    try:
        hello = side.hello(START_WAIT_S, lambda: proc.poll() is None)
        table = factory.load_bus_config(bus_config or DEFAULT_BUS_CONFIG[bus])
        table = {**table, bus: dict(table.get(bus, {}))}
        if bus == "can":
            table["can"]["channel"] = hello["channel"]
        else:
            table["mavlink"]["url"] = hello["url"]
        driver = factory.make_thruster_bus(table)
        hw = BusHardware(driver, side, pass_truth=True)
        hw.stop_commands_at = stop_commands_at
        hw.simulator = proc

        t0 = time.perf_counter()
        try:
            run_in_process(core, hw, rate, duration, timeseries=rec)
        except SimulatorEnded:
            completed = False
        wall = time.perf_counter() - t0
    finally:
        rc = _stop(proc, EXIT_WAIT_S)
        err = proc.stderr.read().decode(errors="replace") if proc.stderr else ""
        if proc.stderr:
            proc.stderr.close()
        side.close()
        sim_report = json.loads(report_path.read_text()) if report_path.exists() else {}
        tmp.cleanup()
    if rc != 0:
        raise BusLoopError(f"the simulator exited with {rc}: {err[-2000:]}")
    d = hw.driver
    bus_summary = {
        "kind": bus,
        "config": bus_config or DEFAULT_BUS_CONFIG[bus],
        "driver_drops": dict(d.drops),
        "driver_drops_total": d.drops.total,
        "late_ticks": hw.late_ticks,
        "frames_announced": hw.frames_announced,
        "late_log": hw.late_log[:20],
        "max_tick_wait_s": hw.max_wait_s,
        "healthy_mask_changes": hw.mask_log,
        "simulator": sim_report,
    }
    for name in ("frames_rx", "frames_tx", "commands_sent", "reads_capped"):
        if hasattr(d, name):
            bus_summary[name] = getattr(d, name)
    if can_log:
        bus_summary["can_log"] = str(can_log)
    summary = run_summary(opts, vehicle.name, rate, duration, rec, core, wall, completed=completed,
                          bus=bus_summary)
    result = SimResult(opts, rec, summary, core, hw, wall)
    if out_dir is not None:
        write_outputs(result, out_dir, plots=plots)
    return result


def command_log_matches(can_log, timeseries: dict, rate_hz: float, thrust_map) -> dict:
    """Check the RawCommand transfers of a candump log against the commanded thrust, tick by tick.

    Each log transfer of ``uavcan.equipment.esc.RawCommand`` is decoded with the ``dronecan``
    package (:func:`drivers.can.candump.read_transfers`); the first one of tick ``k`` (its time
    stamp is the tick's simulation time) must equal the int14 values of the commanded thrust
    ``u_cmd1..8`` of that tick through the documented map ``force_to_normalized`` →
    ``normalized_to_int14``, or zeros when the tick was disarmed.

    Returns
    -------
    dict
        ``ticks`` compared, ``matched``, ``mismatched`` (first few as ``(k, logged, expected)``),
        ``missing`` ticks without a logged command.
    """
    from drivers.can import candump, codec  # noqa: PLC0415
    from rov_hil.allocation.thruster_map import normalized_to_int14  # noqa: PLC0415

    logged: dict[int, tuple] = {}
    for tr in candump.read_transfers(can_log, dtid=codec.RawCommand.DTID):
        k = int(round(tr.t * rate_hz))
        logged.setdefault(k, tuple(int(v) for v in tr.message.cmd))
    n_th = sum(1 for c in timeseries if c.startswith("u_cmd"))
    force = np.column_stack([timeseries[f"u_cmd{i + 1}"] for i in range(n_th)])
    armed = timeseries["armed"]
    ticks = np.round(timeseries["t"] * rate_hz).astype(int)
    matched, missing, bad = 0, [], []
    for row, k in enumerate(ticks):
        expected = tuple(int(v) for v in normalized_to_int14(thrust_map.force_to_normalized(force[row]))) \
            if armed[row] else (0,) * n_th
        got = logged.get(int(k))
        if got is None:
            missing.append(int(k))
        elif got == expected:
            matched += 1
        else:
            bad.append((int(k), got, expected))
    return {"ticks": len(ticks), "matched": matched, "mismatched": len(bad), "first_mismatches": bad[:5],
            "missing": missing[:20], "n_missing": len(missing), "transfers_in_log": len(logged)}
