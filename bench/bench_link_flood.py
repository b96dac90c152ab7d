"""A flood on the operator port against the control loop: the link in its own node vs. inside the tick.

Each run is ``rov-hil sil --realtime --gcs udpin:127.0.0.1:PORT`` station keeping at 200 Hz with
the EKF, started as a command so that an older checkout (``--baseline DIR``, e.g. a ``git worktree``
of the previous commit, whose control node parsed MAVLink inside its tick) runs side by side. A
pymavlink ground station (system id 255) arms the vehicle in POSHOLD; ``--settle`` seconds later a
second process sends traffic the link must ignore — HEARTBEATs from system id 77, which is not on
the allow-list — at ``--rate`` datagrams/s for ``--flood`` seconds, in bursts every 10 ms, while
the ground station keeps its 1 Hz heartbeat and 20 Hz neutral sticks.

Printed per cell (quiet run, flood run): the control node's deadline misses and compute p50/p99
over the flood window (from the flight log's ``control/status``), whether the vehicle stayed armed
in POSHOLD through it, the largest distance from where the flood began, and the datagrams sent;
then the ratios between this checkout and the baseline.

Usage::

    python bench/bench_link_flood.py [--rate 20000] [--flood 12] [--settle 4] [--baseline DIR] [--repeat 1]

Every process it starts is bounded in time and stopped by pid.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parents[1]
POSHOLD = 16

FLOODER = r"""
import sys, time, socket
from pymavlink.dialects.v20 import ardupilotmega as mavlink
port, rate, seconds = int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3])
class W:
    def write(self, b): pass
mav = mavlink.MAVLink(W(), srcSystem=77, srcComponent=1)
pkt = mav.heartbeat_encode(6, 8, 0, 0, 0).pack(mav)
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
per_burst = max(1, int(round(rate * 0.01)))
sent, t0 = 0, time.monotonic()
k = 0
while time.monotonic() - t0 < seconds:
    for _ in range(per_burst):
        try:
            s.sendto(pkt, ("127.0.0.1", port)); sent += 1
        except OSError:
            pass
    k += 1
    time.sleep(max(0.0, t0 + 0.01 * k - time.monotonic()))
print(sent, flush=True)
"""


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def package(repo: Path) -> str:
    return "rov_hil_app" if (repo / "rov_hil_app").is_dir() else "rov_hil"


class Station:
    """A pymavlink ground station on udpout: 1 Hz heartbeat, 20 Hz neutral sticks, arm in POSHOLD."""

    def __init__(self, port: int):
        from pymavlink import mavutil

        self.m = mavutil
        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255, source_component=190)
        self.armed_ack = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    def _loop(self):
        mav, L = self.conn.mav, self.m.mavlink
        next_hb = next_mc = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_hb:
                mav.heartbeat_send(L.MAV_TYPE_GCS, L.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                next_hb = now + 1.0
                if not self.armed_ack.is_set():
                    mav.set_mode_send(1, L.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, POSHOLD)
                    mav.command_long_send(1, 1, L.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
            if now >= next_mc:
                mav.manual_control_send(1, 0, 0, 500, 0, 0)
                next_mc = now + 0.05
            m = self.conn.recv_match(blocking=True, timeout=0.01)
            while m is not None:
                if m.get_type() == "COMMAND_ACK" and m.command == 400 and m.result == 0:
                    self.armed_ack.set()
                m = self.conn.recv_match(blocking=False)

    def close(self):
        self._stop.set()
        self._thread.join(5)
        self.conn.close()


def one(repo: Path, out: Path, rate: float, flood: float, settle: float, seed: int) -> dict:
    from rov_hil.runtime.recorder import read_log  # this checkout's reader: the log format is the same
    from rov_hil.runtime.timeseries import read_csv

    port = free_udp_port()
    duration = settle + flood + 6.0
    argv = [sys.executable, "-m", package(repo), "sil", "--realtime", "--scenario", "station-keeping",
            "--duration", str(duration), "--seed", str(seed), "--no-plots", "--gcs", f"udpin:127.0.0.1:{port}",
            "--out", str(out)]
    env = {**os.environ, "PYTHONPATH": str(repo)}
    proc = subprocess.Popen(argv, cwd=repo, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    gcs, flooder, sent = None, None, 0
    try:
        gcs = Station(port)
        if not gcs.armed_ack.wait(60.0):
            raise RuntimeError("the vehicle never acknowledged the arm request")
        t_armed = time.monotonic()
        time.sleep(settle)
        t_flood = time.monotonic()
        if rate > 0:
            flooder = subprocess.Popen([sys.executable, "-c", FLOODER, str(port), str(rate), str(flood)],
                                       stdout=subprocess.PIPE, text=True)
            sent = int(flooder.communicate(timeout=flood + 30)[0].strip() or 0)
        else:
            time.sleep(flood)
        t_end = time.monotonic()
        stdout, _ = proc.communicate(timeout=duration + 120)
    finally:
        if gcs is not None:
            gcs.close()
        for p in (flooder, proc):
            if p is not None and p.poll() is None:
                os.kill(p.pid, signal.SIGTERM)
                p.wait(10)
    if proc.returncode not in (0, 1):  # 1: an acceptance check failed, which the summary reports
        raise RuntimeError(f"{' '.join(argv)} failed:\n{stdout[-3000:]}")
    summary = json.loads((out / "summary.json").read_text())
    log = read_log(out / "flight.mcap")
    t = log.column("/control/status", "t_sample")
    mode, armed = log.column("/control/status", "mode"), log.column("/control/status", "armed")
    compute = log.column("/control/status", "compute")
    overruns = log.column("/control/status", "overruns")
    # the flood window on the run's time base: the launcher's epoch is t = 0 on CLOCK_MONOTONIC
    epoch = summary["epoch_ns"] / 1e9
    a, b = t_flood - epoch, t_end - epoch
    w = (t >= a) & (t <= b)
    ts = read_csv(out / "timeseries.csv")
    sel = (ts["t"] >= a) & (ts["t"] <= b)
    p = np.column_stack([ts["x"], ts["y"], ts["z"]])[sel]
    ticks = int(w.sum())
    missed = int(overruns[w][-1] - overruns[w][0]) if ticks else 0
    return {"miss_pct": 100.0 * missed / max(ticks + missed, 1), "ticks": ticks,
            "compute_p50_ms": 1e3 * float(np.percentile(compute[w], 50)),
            "compute_p99_ms": 1e3 * float(np.percentile(compute[w], 99)),
            "armed_poshold": bool(((armed[w] == 1) & (mode[w] == POSHOLD)).all()),
            "drift_cm": 100.0 * float(np.max(np.linalg.norm(p - p[0], axis=1))) if len(p) else float("nan"),
            "sent": sent, "sent_rate": sent / flood if flood else 0.0, "armed_after_s": time.monotonic() - t_armed}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rate", type=float, default=20000.0, help="[datagrams/s] of the flood")
    ap.add_argument("--flood", type=float, default=12.0, help="[s] flood length")
    ap.add_argument("--settle", type=float, default=4.0, help="[s] armed in POSHOLD before the flood")
    ap.add_argument("--baseline", default=None, help="another checkout to run side by side")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--seed", type=int, default=3)
    a = ap.parse_args()
    repos = [("this", HERE)] + ([("baseline", Path(a.baseline).resolve())] if a.baseline else [])
    results: dict = {}
    with tempfile.TemporaryDirectory(prefix="bench-flood-") as tmp:
        for k in range(a.repeat):
            for label, repo in repos:
                for rate in (0.0, a.rate):
                    cell = f"{label} {'flood' if rate else 'quiet'}"
                    r = one(repo, Path(tmp) / f"{label}-{int(rate)}-{k}", rate, a.flood, a.settle, a.seed + k)
                    results.setdefault(cell, []).append(r)
                    print(f"{cell:15s} run {k}: misses {r['miss_pct']:.2f} % of {r['ticks']} ticks, compute p50/p99 "
                          f"{r['compute_p50_ms']:.2f}/{r['compute_p99_ms']:.2f} ms, armed in POSHOLD "
                          f"{r['armed_poshold']}, drift {r['drift_cm']:.2f} cm, sent {r['sent']} "
                          f"({r['sent_rate']:.0f}/s)", flush=True)
    print("\nworst of the repeats (most misses):")
    worst = {c: max(rs, key=lambda r: r["miss_pct"]) for c, rs in results.items()}
    for c, r in worst.items():
        print(f"  {c:15s} misses {r['miss_pct']:.2f} %, compute p99 {r['compute_p99_ms']:.2f} ms, "
              f"armed in POSHOLD {r['armed_poshold']}, drift {r['drift_cm']:.2f} cm")
    if a.baseline:
        for kind in ("quiet", "flood"):
            x, y = worst[f"this {kind}"], worst[f"baseline {kind}"]
            print(f"  {kind}: compute p99 this/baseline ×{x['compute_p99_ms'] / y['compute_p99_ms']:.3f}; misses "
                  f"{x['miss_pct']:.2f} % vs {y['miss_pct']:.2f} %")
    return 0


if __name__ == "__main__":
    sys.exit(main())
