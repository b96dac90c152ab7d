"""The simulated vehicle behind its device firmware, as a process of its own: the bus side of ``sil --bus``.

Run as ``python -m firmware_sim.bus_vehicle --bus can|mavlink --side-port PORT ...`` by
:func:`rov_hil_app.jobs.sil_bus.run_bus_loop`; the control process runs the real driver against it.

What is simulated here: the truth plant, the thrusters and the sensors of
:func:`firmware_sim.inprocess.create` (``sensors="default"``), and the device firmware the drivers
talk to —

* ``--bus can``: :class:`~firmware_sim.bus.can_vehicle.SimulatedCanVehicle` on an emulated slcan
  adapter (a pty at ``--link``): eight ESC nodes, the arm-encoder, IMU and pressure nodes. The
  sensor samples travel as DroneCAN frames, stamped with their sample time.
* ``--bus mavlink``: :class:`~firmware_sim.devices.mavlink_io_board.MavlinkIoBoard` on a loopback
  UDP socket. The board carries only thruster commands and output reports, so the sensor samples
  travel on the side channel below (on a vehicle with a MAVLink I/O board they come from their own
  drivers; the side channel stands for those).

Side channel (loopback UDP, one datagram per message; chosen over Zenoh because it needs no router
or session, is ordered and lossless on loopback in practice, and each tick's data fit one datagram).
Simulator → control, per tick ``k`` once the sensors of tick ``k`` are on the bus:

    TICK  = b"RHT1" u32 tick  f64 t [s]  u32 n_arm  u32 n_imu  u32 n_depth  u32 frames_to_host
            then contract payloads (rov_hil.contract.messages encoding), each as u16 length + bytes:
            SimTruth at t (ground truth for the records, never used for control), and with
            ``--bus mavlink`` the sensor samples published during the tick.

``n_*`` are the sensor samples put on the CAN bus so far (cumulative; 0 with MAVLink) and
``frames_to_host`` all frames sent to the host so far, fuzz included: the control side reads its
driver until it has seen them, which makes the loop lockstep over an asynchronous pty. Other
messages: ``HELLO`` (simulator → control, once: ``b"RHH1"`` + UTF-8 JSON with ``channel`` or
``url``), ``CMD`` (control → simulator after each command write: ``b"RHC1"`` u32 tick; only a
wake-up hint — the command itself must arrive on the bus), ``BYE`` (control → simulator:
``b"RHB1"``, the control side has deactivated) and ``END`` (simulator → control: ``b"RHE1"``).

Lockstep, tick ``k`` at ``t = k / rate``: send TICK k; wait until the bus delivers the controller's
command (``step(t)`` ≥ 1, bounded by ``--command-wait-s`` of wall time); apply the ESC / board
outputs over [t, t + dt) and integrate; publish the sensors sampled meanwhile. If a command does not
come in time the simulator stops waiting and runs free for ``--coast-s`` of simulated time, so the
ESC (or board) command timeout acts as it would on the vehicle, then ends. At the end it writes a
JSON report (``--report``).
"""

from __future__ import annotations

import argparse
import json
import math
import random
import select
import socket
import struct
import sys
import time
from pathlib import Path

import numpy as np

from rov_hil.config import load_vehicle
from rov_hil.contract.messages import ArmJoints, ImuSample, SimTruth, decode

TICK_MAGIC, HELLO_MAGIC, CMD_MAGIC, BYE_MAGIC, END_MAGIC = b"RHT1", b"RHH1", b"RHC1", b"RHB1", b"RHE1"
_TICK = struct.Struct("<4sIdIIII")
_LEN = struct.Struct("<H")
_CMD = struct.Struct("<4sI")
MAX_DATAGRAM = 65507  # [bytes] largest UDP payload


# --- side-channel messages ----------------------------------------------------------------------
def pack_tick(tick: int, t: float, counts: tuple[int, int, int, int], payloads) -> bytes:
    """A TICK datagram (see the module docstring)."""
    out = bytearray(_TICK.pack(TICK_MAGIC, tick, t, *counts))
    for p in payloads:
        b = p.encode()
        out += _LEN.pack(len(b)) + b
    return bytes(out)


def unpack_tick(data: bytes) -> tuple[int, float, tuple[int, int, int, int], list]:
    """Inverse of :func:`pack_tick`: ``(tick, t, counts, payloads)``.

    Raises
    ------
    ValueError
        Not a TICK datagram, or truncated (:class:`~rov_hil.errors.ContractError` is a ValueError).
    """
    if len(data) < _TICK.size or data[:4] != TICK_MAGIC:
        raise ValueError(f"not a TICK datagram ({len(data)} bytes)")
    magic, tick, t, *counts = _TICK.unpack_from(data)
    payloads = []
    i = _TICK.size
    while i < len(data):
        if i + _LEN.size > len(data):
            raise ValueError("truncated payload length")
        (n,) = _LEN.unpack_from(data, i)
        i += _LEN.size
        if i + n > len(data):
            raise ValueError("truncated payload")
        payloads.append(decode(data[i:i + n]))
        i += n
    return tick, t, tuple(counts), payloads


def pack_cmd(tick: int) -> bytes:
    """A CMD hint datagram."""
    return _CMD.pack(CMD_MAGIC, tick)


# --- fuzz frames ---------------------------------------------------------------------------------
def fuzz_frames(rng: random.Random, genuine: list, n: int, device_nodes: set, known_dtids: list) -> list:
    """``n`` random or mutated classic CAN frames ``(can_id, data)`` to put on the bus beside ``genuine``.

    Half are random (any 29-bit id, 0..8 random bytes; a fifth aimed at a data type the driver
    decodes), half mutations of this tick's genuine frames (bit flips, byte changes, truncation,
    growth, tail-byte flips, another data type, a replay). Everything aimed at a known data type
    comes from a node id no device uses, and never as a complete single-frame transfer: CAN has no
    authentication, so a well-formed transfer from a device's own node id is genuine traffic to any
    receiver, not a malformed frame.
    """
    out = []
    foreign = [i for i in range(1, 128) if i not in device_nodes]
    for _ in range(n):
        if genuine and rng.random() < 0.5:
            can_id, data = rng.choice(genuine)
            d = bytearray(data)
            kind = rng.randrange(7)
            if kind == 0 and d:
                for _ in range(rng.randint(1, 3)):
                    i = rng.randrange(len(d))
                    d[i] ^= 1 << rng.randrange(8)
            elif kind == 1 and d:
                d[rng.randrange(len(d))] = rng.randrange(256)
            elif kind == 2:
                d = d[: rng.randrange(len(d) + 1)]
            elif kind == 3:
                d = (d + bytes(rng.randrange(256) for _ in range(rng.randint(1, 4))))[:8]
            elif kind == 4 and d:
                d[-1] ^= rng.choice((0x80, 0x40, 0x20, 0x01, 0x1F, 0xE0))
            elif kind == 5:
                can_id = (can_id & ~(0xFFFF << 8)) | (rng.choice(known_dtids) << 8)
            can_id = (can_id & ~0x7F) | rng.choice(foreign)
        else:
            can_id = rng.getrandbits(29)
            d = bytearray(rng.randbytes(rng.randint(0, 8)))
            if rng.random() < 0.2:
                can_id = (can_id & ~(0xFFFF << 8)) | (rng.choice(known_dtids) << 8)
            if (can_id >> 8) & 0xFFFF in known_dtids and not can_id & 0x80:
                can_id = (can_id & ~0x7F) | rng.choice(foreign)
        if d and (d[-1] & 0xC0) == 0xC0 and (can_id >> 8) & 0xFFFF in known_dtids:
            d[-1] &= ~0x40  # a start frame that never ends, not a forged single-frame transfer
        out.append((can_id & 0x1FFFFFFF, bytes(d)))
    return out


# --- the simulator process ---------------------------------------------------------------------
class _Side:
    """The simulator's end of the side channel."""

    def __init__(self, port: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.connect(("127.0.0.1", port))
        self.sock.setblocking(False)
        self.bye = False

    def send(self, data: bytes) -> None:
        if len(data) > MAX_DATAGRAM:
            raise ValueError(f"side-channel datagram of {len(data)} bytes exceeds {MAX_DATAGRAM}")
        try:
            self.sock.send(data)
        except (BlockingIOError, ConnectionRefusedError):
            pass  # the control side is gone or not yet listening: the bounded waits handle it

    def wait(self, timeout: float) -> None:
        """Block up to ``timeout`` [s] for a hint from the control side; note a BYE."""
        r, _, _ = select.select([self.sock], [], [], timeout)
        if not r:
            return
        for _ in range(1000):
            try:
                data = self.sock.recv(MAX_DATAGRAM)
            except (BlockingIOError, ConnectionRefusedError):
                return
            if data[:4] == BYE_MAGIC:
                self.bye = True

    def close(self) -> None:
        self.sock.close()


def _parse_args(argv):
    p = argparse.ArgumentParser(prog="python -m firmware_sim.bus_vehicle", description=__doc__.splitlines()[0])
    p.add_argument("--bus", choices=("can", "mavlink"), required=True)
    p.add_argument("--side-port", type=int, required=True, help="UDP port of the control side on 127.0.0.1")
    p.add_argument("--ticks", type=int, required=True, help="lockstep ticks k = 0..ticks-1")
    p.add_argument("--rate-hz", type=float, required=True)
    p.add_argument("--vehicle", default=None)
    p.add_argument("--conditions", default="paper")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-disturbance", action="store_true")
    p.add_argument("--link", default=None, help="CAN: symlink path of the slcan pty")
    p.add_argument("--can-log", default=None, help="CAN: candump .log of every frame on the bus")
    p.add_argument("--esc-command-timeout-s", type=float, default=0.2)
    p.add_argument("--esc-off", action="append", default=[], metavar="INDEX@T",
                   help="ESC (or board output) INDEX (0-based) loses power at simulated time T [s]")
    p.add_argument("--fuzz-frames", type=int, default=0, help="CAN: random / mutated frames to inject in total")
    p.add_argument("--fuzz-per-tick", type=int, default=20)
    p.add_argument("--fuzz-start-s", type=float, default=1.0)
    p.add_argument("--fuzz-seed", type=int, default=0)
    p.add_argument("--command-wait-s", type=float, default=5.0, help="[s] wall-clock wait for one command")
    p.add_argument("--open-wait-s", type=float, default=20.0, help="[s] wall-clock wait for the driver to connect")
    p.add_argument("--coast-s", type=float, default=1.0, help="[s] simulated time run on after a missed command")
    p.add_argument("--report", default=None, help="JSON report written at the end")
    return p.parse_args(argv)


def main(argv=None) -> int:
    """Run the simulated vehicle until its last tick (see the module docstring); returns the exit code."""
    a = _parse_args(sys.argv[1:] if argv is None else argv)
    from firmware_sim.inprocess import create  # noqa: PLC0415 — the plant is built only in this process

    vehicle = load_vehicle(a.vehicle) if a.vehicle else load_vehicle()
    hw = create(vehicle, conditions=a.conditions, seed=a.seed, eta0=np.zeros(6), disturbance=not a.no_disturbance,
                sensors="default")
    plant, bank = hw.plant, hw.thrusters
    dt = 1.0 / a.rate_hz
    esc_off = sorted((float(s.split("@")[1]), int(s.split("@")[0])) for s in a.esc_off)
    side = _Side(a.side_port)
    report: dict = {"bus": a.bus, "ticks_done": 0, "commands_missed": 0, "free_run_from_s": None,
                    "t_last_command_s": None, "t_outputs_zero_s": None, "fuzz_injected": 0, "esc_off": a.esc_off}
    rng = random.Random(a.fuzz_seed)
    if a.bus == "can":
        from drivers.can import codec  # noqa: PLC0415
        from firmware_sim.bus import can_vehicle as cv  # noqa: PLC0415

        dev = cv.SimulatedCanVehicle.on_pty(a.link, esc_count=vehicle.thrusters.count,
                                            esc_command_timeout_s=a.esc_command_timeout_s, can_log=a.can_log)
        device_nodes = {n.node_id for n in dev.nodes}
        known_dtids = sorted(codec.MESSAGES)
        side.send(HELLO_MAGIC + json.dumps({"channel": dev.channel}).encode())
        deadline = time.monotonic() + a.open_wait_s
        while not dev.adapter.is_open and time.monotonic() < deadline:
            dev.adapter.receive()  # the driver opens the channel; the devices boot once it is open
            side.wait(0.002)
    else:
        from firmware_sim.bus.mavlink_endpoints import UdpEndpoint  # noqa: PLC0415
        from firmware_sim.devices.mavlink_io_board import MavlinkIoBoard  # noqa: PLC0415

        dev = MavlinkIoBoard(UdpEndpoint("127.0.0.1", 0))
        side.send(HELLO_MAGIC + json.dumps({"url": dev.endpoint.url}).encode())
    counts = [0, 0, 0]
    pending: list = []  # sensor samples of the tick, published after the integration
    free_run_until = math.inf
    wall0 = time.perf_counter()
    wait_wall = 0.0
    try:
        for k in range(a.ticks):
            t = k * dt
            if t > free_run_until:
                break
            while esc_off and esc_off[0][0] <= t + 1e-12:
                i = esc_off.pop(0)[1]
                if a.bus == "can":
                    dev.escs[i].powered = False
                bank.efficiency[i] = 0.0  # a dead ESC (or output) drives nothing
            # sensors of tick k onto the bus (CAN) or into the TICK datagram (MAVLink)
            sent_samples = []
            if a.bus == "can":
                for s in pending:
                    dev.publish_sensors(s.t_sample, [s])
                    counts[0 if isinstance(s, ArmJoints) else 1 if isinstance(s, ImuSample) else 2] += 1
                if a.fuzz_frames and t >= a.fuzz_start_s and report["fuzz_injected"] < a.fuzz_frames:
                    genuine = []
                    for s in pending:  # frames the devices would send, generated but not sent
                        if isinstance(s, ImuSample):
                            genuine += dev.imu.codec.frames(codec.RawImu(timestamp_usec=int(t * 1e6)), k & 31,
                                                            cv.IMU_NODE_ID, 16)
                    genuine += dev.codec.frames(codec.EscStatus(esc_index=rng.randrange(8)), k & 31,
                                                cv.ESC_NODE_BASE + rng.randrange(8), 16)
                    n = min(a.fuzz_per_tick, a.fuzz_frames - report["fuzz_injected"])
                    dev.inject(t, fuzz_frames(rng, genuine, n, device_nodes, known_dtids))
                    report["fuzz_injected"] += n
                frames_to_host = dev.frames_to_host - dev.adapter.drops.get("closed", 0)  # delivered while open
            else:
                sent_samples = pending
                frames_to_host = 0
            pending = []
            truth = SimTruth(seq=k, t_sample=t, t_publish=t, eta=plant.eta, nu=plant.nu, thrust=bank.force.copy())
            if not math.isfinite(free_run_until):
                side.send(pack_tick(k, t, (*counts, frames_to_host), [truth, *sent_samples]))
            # wait for the controller's command of tick k (on the bus), bounded
            got = dev.step(t)
            if not math.isfinite(free_run_until):
                w0 = time.perf_counter()
                deadline = time.monotonic() + a.command_wait_s
                while not got and time.monotonic() < deadline and not side.bye:
                    side.wait(0.001)
                    if a.bus == "can":
                        dev.adapter.link.flush()
                    got = dev.step(t)
                wait_wall += time.perf_counter() - w0
                if not got:  # the control side stopped: end the lockstep, run on alone on the ESC timeout
                    report["commands_missed"] += 1
                    report["free_run_from_s"] = t
                    free_run_until = t + a.coast_s
                    side.send(END_MAGIC)
            if got:
                report["t_last_command_s"] = t
            u = dev.outputs(t)
            if report["t_outputs_zero_s"] is None and report["free_run_from_s"] is not None and not np.any(u):
                report["t_outputs_zero_s"] = t
            pending.extend(hw.advance(t, dt, u))  # the plant driven by what the ESCs output
            report["ticks_done"] = k + 1
        # the control side deactivates (one zero command) and says BYE; take both, bounded
        t_end = report["ticks_done"] * dt
        deadline = time.monotonic() + a.command_wait_s
        while not side.bye and time.monotonic() < deadline and not math.isfinite(free_run_until):
            dev.step(t_end - dt)
            side.wait(0.002)
        linger = time.monotonic() + 0.2
        while time.monotonic() < linger:
            dev.step(t_end - dt)
            side.wait(0.002)
        report["final_outputs"] = dev.outputs(t_end - dt).tolist()
        report["commands_received"] = dev.commands_received
        report["wall_s"] = time.perf_counter() - wall0
        report["command_wait_wall_s"] = wait_wall
        report["sensor_samples_on_bus"] = counts
        if a.bus == "can":
            report["frames_to_host"] = dev.frames_to_host
            report["frames_from_host"] = dev.frames_from_host
            report["drops"] = {**dict(dev.drops), **{f"codec.{k}": v for k, v in dev.codec.drops.items()},
                               **{f"adapter.{k}": v for k, v in dev.adapter.drops.items()},
                               **{f"pty.{k}": v for k, v in dev.adapter.link.drops.items()}}
        else:
            report["drops"] = {**dict(dev.drops), **{f"udp.{k}": v for k, v in dev.endpoint.drops.items()}}
        if not math.isfinite(free_run_until):
            side.send(END_MAGIC)
    finally:
        if a.bus == "can":
            dev.close()
        else:
            dev.endpoint.close()
        side.close()
        if a.report:
            Path(a.report).write_text(json.dumps(report, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
