"""DroneCAN bus benchmark: codec speed, frames per second and bus load, driver CPU per tick.

Runs the driver against the simulated vehicle in one process (lockstep, simulated time), captures
every frame on the bus, and reports:

- codec: µs per message for the hand codec and the ``dronecan`` reference, and their ratio;
- arm encoding: the vehicle pose error that 14-bit counts (the vendor message) and float16 angles
  (the standard ``actuator.Status``) cause through the arm's forward kinematics;
- traffic: frames per second by message and the bus load at 1 Mbit/s, from the exact bit length of
  every frame (stuff bits included, :mod:`drivers.can.wire`), for 200 Hz and 1 kHz loops;
- driver CPU per tick (``read`` + ``write``, p50 / p99 / max) on python-can's virtual bus and through
  the emulated slcan adapter on a pseudo-terminal, with python-can's ``slcan`` and with ``slcan_bulk``.

Usage: ``python bench/bench_can.py [--seconds S]`` (simulated seconds per scenario, default 2; every
loop is bounded by that count).
"""

from __future__ import annotations

import argparse
import time
import uuid
from collections import Counter

import numpy as np

from drivers.can import can_id, codec, reference
from drivers.can.config import CanBusConfig
from drivers.can.driver import DroneCanDriver
from drivers.can.transfer import Reassembler, segment
from drivers.can.wire import frame_bits
from drivers.failures import DropCounter
from firmware_sim.bus.can_vehicle import SENSOR_NODE_IDS, SimulatedCanVehicle
from rov_hil.contract.messages import ArmJoints, DepthSample, ImuSample, ThrusterCommand

BITRATE = 1_000_000  # [bit/s]


def per_call_us(fn, n: int) -> float:
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n * 1e6


def bench_codec() -> None:
    cmd = codec.RawCommand((100, -200, 300, -400, 500, -600, 700, -800))
    status = codec.EscStatus(1, 16.0, 2.5, 300.0, 1200, 30, 3)
    imu = codec.RawImu(123, 0.005, (0.1, 0.2, 0.3), (5e-4, 1e-3, 1.5e-3), (0.0, 0.0, -9.81), (0.0, 0.0, -0.049))
    status_frames = segment(status.encode(), 1, status.BASE_CRC)
    status_id = can_id.message_id(16, status.DTID, 20)
    imu_payload = imu.encode()
    dc = reference.dronecan_module()

    def fast_status_rx():
        r = Reassembler(DropCounter())
        for f in status_frames:
            p = r.push(0.0, (1034, 20), f, status.BASE_CRC, 16)
        codec.EscStatus.decode(p)

    def ref_status_rx():
        tr = dc.transport.Transfer()
        tr.from_frames([dc.transport.Frame(status_id, f) for f in status_frames])

    rows = [
        ("RawCommand encode + segment", lambda: segment(cmd.encode(), 1, cmd.BASE_CRC),
         lambda: reference.to_frames(cmd, 1, 10, 8), 2000, 200),
        ("esc.Status reassemble + decode", fast_status_rx, ref_status_rx, 2000, 200),
        ("ahrs.RawIMU decode", lambda: codec.RawImu.decode(imu_payload),
         lambda: reference.decode(1003, imu_payload), 2000, 100),
    ]
    print("codec                               hand [µs]   dronecan [µs]   ratio")
    for name, fast, ref, n_fast, n_ref in rows:
        a, b = per_call_us(fast, n_fast), per_call_us(ref, n_ref)
        print(f"  {name:32s} {a:9.1f}   {b:13.1f}   {b / a:5.1f}x")


class Tap:
    """Wraps a simulated-vehicle adapter and records every frame in both directions."""

    def __init__(self, inner):
        self.inner = inner
        self.frames: list[tuple[int, bytes]] = []
        self.channel = inner.channel
        self.drops = inner.drops

    def receive(self):
        got = self.inner.receive()
        self.frames += [(f.can_id, f.data) for f in got]
        return got

    def send(self, frames):
        self.frames += list(frames)
        self.inner.send(frames)

    def close(self):
        self.inner.close()

    def __getattr__(self, name):
        return getattr(self.inner, name)


def run_scenario(loop_hz: float, sensor_hz: float, seconds: float, transport: str):
    """Lockstep run; returns (captured frames, per-tick driver times [s])."""
    dt = 1.0 / loop_hz
    if transport == "virtual":
        channel = f"bench-{uuid.uuid4().hex}"
        sim = SimulatedCanVehicle.on_python_can("virtual", channel)
        cfg = CanBusConfig(**SENSOR_NODE_IDS, interface="virtual", channel=channel, timestamp_source="bus",
                           max_frames_per_read=2000)
    else:
        sim = SimulatedCanVehicle.on_pty()
        cfg = CanBusConfig(**SENSOR_NODE_IDS, interface=transport, channel=sim.channel, timestamp_source="bus",
                           max_frames_per_read=2000,
                           send_timeout_s=0.05 if transport == "slcan" else 0.0005,
                           options={"sleep_after_open": 0.0, "timeout": 0.0})
    tap = Tap(sim.adapter)
    sim.adapter = tap
    drv = DroneCanDriver(cfg)
    drv.configure()
    drv.activate()
    cmd = ThrusterCommand(armed=1, normalized=np.linspace(-0.5, 0.5, 8))
    sensor_every = max(1, round(loop_hz / sensor_hz))
    ticks = int(round(seconds * loop_hz))
    times = np.empty(ticks)
    try:
        for k in range(ticks):
            t = k * dt
            if k % sensor_every == 0:
                sim.publish_sensors(t, [ArmJoints(joints=np.full(6, 0.1)), ImuSample(gyro=np.zeros(3), accel=np.zeros(3)),
                                        DepthSample(depth=1.0)])
                if transport != "virtual":
                    time.sleep(0.0002)  # the pty hands data over asynchronously; let it arrive in this tick
            t0 = time.perf_counter()
            drv.read(t)
            drv.write(t, cmd)
            times[k] = time.perf_counter() - t0
            n = sim.step(t)
            deadline = time.monotonic() + 1.0
            while not n and time.monotonic() < deadline:
                time.sleep(0.0001)
                n = sim.step(t)
        assert drv.drops.total == 0, dict(drv.drops)
    finally:
        drv.shutdown()
        sim.close()
    return tap.frames, times


def name_of(can_id: int) -> str:
    dtid = (can_id >> 8) & 0xFFFF
    m = codec.MESSAGES.get(dtid)
    return m.NAME.rsplit(".", 2)[-2] + "." + m.NAME.rsplit(".", 1)[-1] if m else str(dtid)


def bench_traffic(seconds: float) -> None:
    scenarios = [(200.0, 200.0), (1000.0, 200.0), (1000.0, 1000.0)]
    for loop_hz, sensor_hz in scenarios:
        frames, times = run_scenario(loop_hz, sensor_hz, seconds, "virtual")
        bits = sum(frame_bits(i, d) for i, d in frames)
        by_msg = Counter(name_of(i) for i, _ in frames)
        print(f"\nloop {loop_hz:.0f} Hz, sensors {sensor_hz:.0f} Hz: {len(frames) / seconds:.0f} frames/s, "
              f"bus load {bits / (BITRATE * seconds) * 100:.1f} % at 1 Mbit/s "
              f"(mean {bits / len(frames):.1f} bit/frame incl. stuffing)")
        for name, n in sorted(by_msg.items(), key=lambda kv: -kv[1]):
            print(f"    {name:28s} {n / seconds:8.0f} frames/s")
        for transport in ("virtual", "slcan_bulk", "slcan"):
            if transport != "virtual":
                _, times = run_scenario(loop_hz, sensor_hz, min(seconds, 1.0), transport)
            us = times * 1e6
            print(f"  driver read+write per tick ({transport:10s}): p50 {np.percentile(us, 50):7.1f} µs   "
                  f"p99 {np.percentile(us, 99):7.1f} µs   max {us.max():7.1f} µs   "
                  f"= {np.mean(us) * loop_hz / 1e4:.1f} % of a core at {loop_hz:.0f} Hz")


def bench_arm_encoding() -> None:
    """Pose error of 14-bit counts (rovhil.ArmJointCounts) vs float16 (actuator.Status).

    Both start from the same 14-bit encoder reading; the standard message then rounds it to float16.
    """
    from drivers.can.driver import counts_to_angles
    from firmware_sim.devices.arm_encoder import angles_to_counts
    from rov_hil.arm import ArmGeometry, ArmIK
    from rov_hil.config import load_vehicle

    geom = ArmGeometry.from_config(load_vehicle("bluerov2_heavy"))
    ik = ArmIK(geom)
    w = 0.5 / 3.0  # the paper's circle: R = 3 m, V = 0.5 m/s, ψ = π/2 + ωt
    poses = [np.array([3 * np.cos(w * t), 3 * np.sin(w * t), 1.0, 0.0, 0.0, np.pi / 2 + w * t])
             for t in np.linspace(0.0, 2 * np.pi / w, 200)]
    poses += [np.array([3.0 * a, 2.5 * a, 2.0 * a, 0.0, 0.0, 1.0 * a]) for a in np.linspace(0.0, 1.0, 100)]
    err = {"14-bit counts (vendor)": [], "counts -> float16 (actuator.Status)": []}
    for eta in poses:
        q = ik.solve(eta)
        exact = geom.forward(q)
        q14 = counts_to_angles(angles_to_counts(q, (0,) * 6, (1,) * 6), (0,) * 6, (1,) * 6)
        q16 = q14.astype(np.float16).astype(float)
        for name, qq in zip(err, (q14, q16)):
            e = geom.forward(qq) - exact
            e[3:] = np.angle(np.exp(1j * e[3:]))
            err[name].append(e)
    print("\narm joint encoding on the circle and point-to-point paths (300 poses), pose error vs exact angles")
    for name, es in err.items():
        es = np.abs(np.array(es))
        pos = np.linalg.norm(es[:, :3], axis=1) * 1e3
        print(f"  {name:36s} position max {pos.max():6.2f} mm  rms {np.sqrt(np.mean(pos ** 2)):6.2f} mm   "
              f"attitude max {es[:, 3:].max() * 1e3:6.2f} mrad")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=2.0, help="simulated seconds per scenario (bounds every loop)")
    args = ap.parse_args()
    bench_codec()
    bench_arm_encoding()
    bench_traffic(args.seconds)


if __name__ == "__main__":
    main()
