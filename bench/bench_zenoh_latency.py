"""Cross-process Zenoh latency on loopback: a sensor sample's publication → the command that used it.

Two processes, multicast scouting off, one listening on 127.0.0.1 and one connecting:

* the *sensor* side (this process) publishes an ``ImuSample`` stamped with ``time.monotonic()`` at a
  fixed rate (absolute deadlines, :class:`~rov_hil.runtime.clock.WallClock`);
* the *control* side (a child process) waits on its mailbox, takes the sample and publishes a
  ``ThrusterCommand`` whose ``t_sample`` is the sample's, as the control node does;
* the sensor side receives the command and measures ``now − t_sample`` (round trip); the control side
  measures ``receive − t_publish`` (one way). ``CLOCK_MONOTONIC`` is shared by the two processes.

This is the transport share of the end-to-end budget (target p99 ≤ 2 ms); the control node adds its
compute time and, when it is not driven by the sensor, the wait for its next tick.

Usage::

    python bench/bench_zenoh_latency.py [--count 2000] [--rate 200] [--direct] [--no-express]

Bounded: ``count`` samples at ``rate``, every wait with a timeout; the child is killed by pid.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np

from rov_hil.contract import keys
from rov_hil.contract.messages import ImuSample, ThrusterCommand
from rov_hil.runtime.clock import WallClock
from rov_hil.runtime.loop_stats import percentile
from rov_hil.runtime.mailbox import Channel, Mailbox
from rov_hil.runtime.zenoh_session import (
    ContractPublisher,
    ZenohSettings,
    free_loopback_port,
    open_session,
    wait_for_peers,
)

VEHICLE = "bench"


def stats_us(values) -> dict:
    a = np.asarray(values) * 1e6
    return {"n": int(a.size), "p50_us": percentile(a, 50), "p99_us": percentile(a, 99),
            "max_us": float(a.max()) if a.size else float("nan")}


def control_side(port: int, count: int, direct: bool, express: bool) -> None:
    """Child: answer each sensor sample with a command carrying its t_sample."""
    mb = Mailbox([Channel("imu", keys.sensor_imu(VEHICLE), ImuSample, depth=64)])
    one_way = []
    with open_session(ZenohSettings.connector(port, gossip_scouting=False)) as session, \
            ContractPublisher(session, keys.thrusters_cmd(VEHICLE), ThrusterCommand, express=express) as pub:
        mb.subscribe(session, direct=direct)
        print("ready", flush=True)
        answered = 0
        deadline = time.monotonic() + 30.0 + count / 50.0
        while answered < count and time.monotonic() < deadline:
            if not mb.wait("imu", 1.0):
                continue
            for s in mb.take_channel("imu"):
                now = time.monotonic()
                one_way.append(now - s.t_publish)
                pub.put(ThrusterCommand(t_sample=s.t_sample, armed=1), t_publish=now)
                answered += 1
        mb.close()
    print(json.dumps({"one_way": stats_us(one_way), "drops": mb.dropped()}), flush=True)


def sensor_side(count: int, rate: float, direct: bool, express: bool) -> dict:
    port = free_loopback_port()
    args = [sys.executable, __file__, "--role", "control", "--port", str(port), "--count", str(count)]
    args += ["--direct"] if direct else []
    args += [] if express else ["--no-express"]
    rtt = []
    mb = Mailbox([Channel("command", keys.thrusters_cmd(VEHICLE), ThrusterCommand, depth=64)])
    with open_session(ZenohSettings.listener(port, gossip_scouting=False)) as session, \
            ContractPublisher(session, keys.sensor_imu(VEHICLE), ImuSample, express=express) as pub:
        mb.subscribe(session, direct=direct)
        child = subprocess.Popen(args, stdout=subprocess.PIPE, text=True)
        try:
            if child.stdout.readline().strip() != "ready":
                raise RuntimeError("control side did not start")
            if not (wait_for_peers(session, 1, 10.0) and pub.wait_matched(10.0)):
                raise RuntimeError("control side did not subscribe")
            for k in range(20):  # warm up the link and both interpreters
                t = time.monotonic()
                pub.put(ImuSample(t_sample=t), t_publish=t)
                mb.wait("command", 1.0)
                mb.take_channel("command")
            clock = WallClock(1.0 / rate)
            for _ in range(count - 20):
                clock.wait()
                t = time.monotonic()
                pub.put(ImuSample(t_sample=t, gyro=np.zeros(3), accel=np.zeros(3)), t_publish=t)
                if mb.wait("command", 1.0):
                    now = time.monotonic()
                    rtt.extend(now - c.t_sample for c in mb.take_channel("command"))
            out, _ = child.communicate(timeout=30)
        finally:
            if child.poll() is None:
                os.kill(child.pid, signal.SIGKILL)
                child.wait(10)
        mb.close()
    child_result = json.loads(out.strip().splitlines()[-1])
    return {"rate_hz": rate, "samples": count - 20, "direct_callbacks": direct, "express": express,
            "round_trip": stats_us(rtt), **child_result, "overruns": clock.overruns}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--role", choices=("sensor", "control"), default="sensor")
    ap.add_argument("--port", type=int, default=0)
    ap.add_argument("--count", type=int, default=2000)
    ap.add_argument("--rate", type=float, default=200.0)
    ap.add_argument("--direct", action="store_true", help="run callbacks on Zenoh's network thread")
    ap.add_argument("--no-express", action="store_true", help="let Zenoh batch publications")
    a = ap.parse_args(argv)
    if a.role == "control":
        control_side(a.port, a.count, a.direct, not a.no_express)
        return 0
    r = sensor_side(a.count, a.rate, a.direct, not a.no_express)
    print(f"zenoh loopback, 2 processes, {r['samples']} samples at {r['rate_hz']:.0f} Hz, "
          f"callbacks {'direct' if r['direct_callbacks'] else 'indirect'}, express {r['express']}")
    for name in ("one_way", "round_trip"):
        s = r[name]
        print(f"  {name:<10}  p50 {s['p50_us']:8.1f} us   p99 {s['p99_us']:8.1f} us   max {s['max_us']:8.1f} us"
              f"   (n={s['n']})")
    print(json.dumps(r))
    return 0


if __name__ == "__main__":
    sys.exit(main())
