"""What the driver node costs: sensor → command latency with and without the bus driver hop, real time.

Three runs of ``rov-hil sil --realtime`` station keeping at 200 Hz (EKF, armed from the start):

* ``keys``    — the simulator publishes the sensor samples on their Zenoh keys (no driver);
* ``can``     — the vehicle's processes: the simulated DroneCAN devices put them on the slcan pty,
  the driver node reads the bus and publishes the keys, and writes the commands back to the bus;
* ``mavlink`` — the sensors on their keys as in ``keys``; the thruster commands go through the
  driver node to the simulated MAVLink I/O board.

Latency per tick, from the control node's flight log: the age of the newest IMU sample at the tick
(``/control/health`` ``sensor_age``: tick time − the sample's ``t_sample``, its measurement time)
plus the time from the tick to the command's publication (``/actuator/thrusters/cmd``
``t_publish − t_sample``). The driver's command hop (the command's ``t_publish`` → written to the
bus) is the driver node's ``command_age``. Printed: p50/p99 of each, and the ratio to ``keys``.

Usage::

    python bench/bench_driver_hop.py [--duration 20] [--kinds keys,can,mavlink] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(HERE))

from rov_hil.runtime.recorder import read_log  # noqa: E402


def run(kind: str, duration: float, out: Path) -> dict:
    argv = [sys.executable, "-m", "rov_hil_app", "sil", "--realtime", "--scenario", "station-keeping",
            "--duration", str(duration), "--no-plots", "--out", str(out)]
    if kind != "keys":
        argv += ["--bus", kind.split("@")[0]]
    if "@" in kind:  # e.g. can@0.003: the control tick's IMU trigger timeout [s]
        argv += ["--trigger-timeout", kind.split("@")[1]]
    done = subprocess.run(argv, capture_output=True, timeout=duration + 120, cwd=HERE)
    if done.returncode not in (0, 1):  # 1: an acceptance check failed, which the summary reports
        raise subprocess.CalledProcessError(done.returncode, argv, done.stdout, done.stderr)
    log = read_log(out / "flight.mcap")
    age_imu = log.column("/control/health", "sensor_age")[:, 1]
    cmd_t = log.column("/actuator/thrusters/cmd", "t_sample")
    cmd_pub = log.column("/actuator/thrusters/cmd", "t_publish")
    keep = cmd_t > 1.0  # after the start-up
    lat = (age_imu + (cmd_pub - cmd_t))[keep]
    lat = lat[np.isfinite(lat)]
    s = json.loads((out / "summary.json").read_text())
    hop = (s.get("driver") or {}).get("command_age") or {}
    return {"kind": kind, "n": int(lat.size), "p50": float(np.percentile(lat, 50)), "p99": float(np.percentile(lat, 99)),
            "cmd_hop_p50": hop.get("p50_s"), "cmd_hop_p99": hop.get("p99_s"),
            "misses_pct": s["loop"]["deadline_miss_pct"], "degraded": s["counters"]["degraded_ticks"]}


def ms(v) -> str:
    return "   -  " if v is None else f"{1000 * v:6.2f}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--out", default=None)
    ap.add_argument("--kinds", default="keys,can,mavlink", help="comma-separated runs; the first is the reference")
    a = ap.parse_args()
    root = Path(a.out) if a.out else Path(tempfile.mkdtemp(prefix="bench-driver-hop-"))
    rows = [run(k, a.duration, root / k.replace("@", "_timeout_")) for k in a.kinds.split(",")]  # "@" would end a serial path
    base = rows[0]
    print(f"sensor (IMU t_sample) → command published, 200 Hz real time, {a.duration:.0f} s each")
    print(f"{'run':8s} {'ticks':>6s} {'p50 ms':>7s} {'p99 ms':>7s} {'×p50':>6s} {'×p99':>6s} "
          f"{'cmd hop p50/p99 ms':>19s} {'misses %':>9s} {'degraded':>9s}")
    for r in rows:
        print(f"{r['kind']:8s} {r['n']:6d} {ms(r['p50'])} {ms(r['p99'])} {r['p50'] / base['p50']:6.2f} "
              f"{r['p99'] / base['p99']:6.2f}   {ms(r['cmd_hop_p50'])}/{ms(r['cmd_hop_p99'])}   "
              f"{r['misses_pct']:8.2f} {r['degraded']:9d}")
    print(f"runs in {root}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
