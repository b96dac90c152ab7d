"""A plain pymavlink ground station for the tests that fly the vehicle over its operator link."""

import queue
import socket
import threading
import time

HOST = "127.0.0.1"


def read_tlog(mavutil, path) -> list:
    """Every message of a .tlog, read as MAVExplorer and mavlogdump.py read one."""
    log = mavutil.mavlink_connection(str(path))
    out = []
    while (m := log.recv_match()) is not None:
        if m.get_type() != "BAD_DATA":
            out.append(m)
    log.close()
    return out


def free_udp_port(host: str = HOST) -> int:
    """A UDP port that is free on ``host`` now (for a ``udpin:`` link the test then points at)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


class Gcs:
    """A plain pymavlink ground station on ``udpout``: heartbeat at 1 Hz, MANUAL_CONTROL at 20 Hz.

    One thread owns the connection; :meth:`do` queues a one-off send for it, received messages
    are kept in :attr:`msgs`. With a signing ``key``, ``signing_timestamp`` [10 µs since
    2015-01-01] starts the signing clock elsewhere than at wall time (a ground station whose clock
    is wrong).
    """

    def __init__(self, mavutil, port, sysid=255, key=None, heartbeat=True, sticks=(0, 0, 500, 0), host=HOST,
                 signing_timestamp=None):
        self.conn = mavutil.mavlink_connection(f"udpout:{host}:{port}", source_system=sysid, source_component=190)
        if key is not None:
            self.conn.setup_signing(key, sign_outgoing=True, initial_timestamp=signing_timestamp)
        self.mavlink = mavutil.mavlink
        self.heartbeat = heartbeat
        self.sticks = sticks  # MANUAL_CONTROL x, y, z, r; None: send none
        self.msgs: list = []
        self._lock = threading.Lock()
        self._jobs: queue.Queue = queue.Queue()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="gcs", daemon=True)
        self._thread.start()

    def _loop(self):
        next_hb = next_mc = 0.0
        mav = self.conn.mav
        while not self._stop.is_set():
            now = time.monotonic()
            while not self._jobs.empty():
                self._jobs.get()(mav)
            if self.heartbeat and now >= next_hb:
                mav.heartbeat_send(self.mavlink.MAV_TYPE_GCS, self.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                next_hb = now + 1.0
            sticks = self.sticks
            if sticks is not None and now >= next_mc:
                mav.manual_control_send(1, *sticks, 0)
                next_mc = now + 0.05
            m = self.conn.recv_match(blocking=True, timeout=0.01)
            while m is not None:
                if m.get_type() != "BAD_DATA":
                    with self._lock:
                        self.msgs.append(m)
                m = self.conn.recv_match(blocking=False)

    def do(self, fn):
        self._jobs.put(fn)

    def arm(self, value=1):
        self.do(lambda mav: mav.command_long_send(1, 1, self.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                                  value, 0, 0, 0, 0, 0, 0))

    def set_mode(self, mode):
        self.do(lambda mav: mav.set_mode_send(1, self.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode))

    def received(self, kind):
        with self._lock:
            return [m for m in self.msgs if m.get_type() == kind]

    def wait(self, pred, timeout):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if pred(self):
                return True
            time.sleep(0.01)
        return pred(self)

    def close(self):
        self._stop.set()
        self._thread.join(5.0)
        self.conn.close()
