"""The MAVLink operator link as a node on the Zenoh contract (``rov-hil link --config FILE``).

The node owns one :class:`~drivers.mavlink.operator_link.OperatorLink` and turns it into the
contract keys, so parsing, signing checks and floods cost this process, never the control tick:

* ground station → ``operator/input``, ``operator/request``, ``setpoint``, ``operator/heartbeat``
  (one per allow-listed GCS heartbeat) and ``operator/param_set``;
* ``state/estimate``, ``control/status``, ``actuator/thrusters/cmd`` → telemetry;
  ``operator/result`` → COMMAND_ACK; ``control/event`` → STATUSTEXT; ``control/param`` →
  PARAM_VALUE.

The mode machine in the control node still decides arming and modes; the link only relays. The
parameter table is the control node's: the link asks its ``control/parameters`` queryable when the
control node's liveliness token appears (again after a restart) and serves what came back.

One loop thread does all link I/O: it sleeps in ``select`` on the link's socket for at most
``poll_period``, then reads at most ``max_datagrams_per_poll`` datagrams (the rest wait in the
kernel's buffer, or are dropped by it under a flood), publishes what they meant and sends what is
due. Its time base (``now``) stamps everything it publishes; the control node times the GCS
heartbeat from when it takes it, on its own clock.

Lifecycle as the other nodes': ``configure`` (socket open, subscribers and publishers declared,
then the liveliness token ``rov/<id>/alive/<name>``) → ``activate`` → ``run`` → ``shutdown``.
"""

from __future__ import annotations

import dataclasses
import select
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable, cast

from drivers.mavlink.operator_link import OperatorLink, ParameterLike
from rov_hil.contract import keys
from rov_hil.contract.messages import (
    ControlEvent,
    ControlStatus,
    Estimate,
    GcsHeartbeat,
    OperatorInput,
    OperatorRequest,
    ParamSet,
    ParamValue,
    RequestResult,
    Setpoint,
    ThrusterCommand,
)
from rov_hil.contract.parameters import decode_table
from rov_hil.errors import ContractError
from rov_hil.runtime.lifecycle import ServingNode, close_all
from rov_hil.runtime.liveliness import AliveToken, LivelinessWatcher
from rov_hil.runtime.mailbox import Channel, Mailbox
from rov_hil.runtime.zenoh_session import Outbox

PUBLISHED = (OperatorInput, OperatorRequest, Setpoint, GcsHeartbeat, ParamSet)
_RETRY_S = 2.0  # [s] ask for the parameter table again after this while none came
_DEPTH = 64  # ring of the answer keys: more than a ground station asks for in one poll period


def link_channels(vehicle: str) -> list[Channel]:
    """What the link node listens to (no age checks: telemetry is sent as the newest there is)."""
    spec = [("estimate", Estimate, 1), ("status", ControlStatus, 1), ("command", ThrusterCommand, 1),
            ("results", RequestResult, _DEPTH), ("events", ControlEvent, _DEPTH), ("answers", ParamValue, _DEPTH)]
    return [Channel(name, keys.key_for(tp, vehicle), tp, depth) for name, tp, depth in spec]


@dataclass
class LinkReport:
    """What a link node did, for its summary."""

    stop_reason: str = ""
    loops: int = 0
    published: dict = field(default_factory=dict)  # payload type → count
    acknowledged: int = 0  # verdicts of the control node handed to the link
    events: int = 0  # control events sent as STATUSTEXT
    parameter_tables: int = 0  # tables received from the control node
    parameter_table_errors: int = 0  # replies that did not decode
    link_drops: dict = field(default_factory=dict)
    link_stats: dict = field(default_factory=dict)
    dropped_inputs: dict = field(default_factory=dict)
    tlog: dict = field(default_factory=dict)  # path, packets each way, write errors and why (empty: none)

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


class LinkNode(ServingNode):
    """The operator-link node (module docstring).

    Parameters
    ----------
    link : OperatorLink
        Made with ``remote_parameters=True``; opened by :meth:`configure`.
    session : zenoh.Session
    vehicle_id : str
    name : str
        Liveliness token name.
    control_node : str
        Name of the control node whose token is watched (its parameter table is fetched each
        time the token appears).
    poll_period : float
        [s] longest sleep of the loop: telemetry and acknowledgement resolution.
    now : callable
        ``now() -> float`` [s], the node's time base.
    """

    def __init__(self, link: OperatorLink, session, vehicle_id: str, *, name: str = "link",
                 control_node: str = "control", poll_period: float = 0.01,
                 now: Callable[[], float] = time.monotonic):
        if not poll_period > 0:
            raise ValueError(f"link node poll_period {poll_period!r} must be > 0 s")
        if not link.remote_parameters:
            raise ValueError("the link node's OperatorLink must have remote_parameters=True (the table is the "
                             "control node's)")
        self.link = link
        self.session = session
        self.vehicle_id = vehicle_id
        self.name = name
        self.control_node = control_node
        self.poll_period = float(poll_period)
        self.now = now
        self.report = LinkReport()
        self._mailbox: Mailbox | None = None
        self._outbox: Outbox | None = None
        self._token: AliveToken | None = None
        self._watcher: LivelinessWatcher | None = None
        self._fds: list[int] = []
        self._hb_t: float | None = None  # the link's newest GCS heartbeat time already published
        self._control_seen = False  # the control node's token was there at the last pass
        self._asked_t = -float("inf")  # [s] when the table was last asked for
        self._tables: list[bytes] = []  # replies of the parameter queryable (Zenoh thread → loop)
        self._lock = threading.Lock()
        self._published = {tp.__name__: 0 for tp in PUBLISHED}

    # --- lifecycle ---------------------------------------------------------------------------
    def on_configure(self) -> None:
        """Open the link, declare subscribers and publishers, then the token."""
        self.link.open()
        try:
            self._mailbox = Mailbox(link_channels(self.vehicle_id)).subscribe(self.session)
            self._outbox = Outbox(self.session, self.vehicle_id, PUBLISHED)
            self._watcher = LivelinessWatcher(self.session, self.vehicle_id)
            self._token = AliveToken(self.session, self.vehicle_id, self.name)
        except BaseException:
            self._close_zenoh()
            self.link.close()
            raise
        fd = self.link.fileno()
        self._fds = [fd] if fd is not None and fd >= 0 else []

    def on_shutdown(self) -> None:
        """Undeclare everything and close the link."""
        try:
            self._close_zenoh()
        finally:
            self.link.close()

    def _close_zenoh(self) -> None:
        close_all(self, "_token", "_watcher", "_outbox", "_mailbox")

    # --- the loop: ServingNode.run calls step() until stopped ---------------------------------
    def step(self) -> None:
        """One pass: wait for the ground station (bounded), relay both ways, send what is due."""
        if self._fds:
            select.select(self._fds, [], [], self.poll_period)
        else:
            time.sleep(self.poll_period)
        t = self.now()
        self.report.loops += 1
        self._fetch_table_when_control_appears(t)
        self._take_tables()
        poll = self.link.poll(t)
        out = self._outbox
        assert out is not None and self._mailbox is not None  # configured
        # requests before sticks: the mode machine decides a tick's requests before it applies its
        # sticks, and a request must not land a tick after the stick input that followed it (an
        # "arm; rc 5 1700" from MAVProxy would then be refused as "sticks not centred")
        for req in poll.requests:  # the link's seq names the request in the control node's verdict
            self._put(out, req, t, seq=req.seq)
        for p in poll.inputs:
            self._put(out, p, t)
        if poll.setpoint is not None:
            self._put(out, poll.setpoint, t)
        if poll.gcs_heartbeat_t is not None and poll.gcs_heartbeat_t != self._hb_t:
            self._hb_t = poll.gcs_heartbeat_t
            self._put(out, GcsHeartbeat(t_sample=t, source=self.link.gcs_heartbeat_source), t)
        for p in poll.param_sets:
            self._put(out, p, t)
        got: dict[str, Any] = self._mailbox.take(None)  # payloads by channel, no age check
        results = got["results"]  # acknowledged; also expires what the control node never answered
        self.link.acknowledge(t, [(r.source, r.request_seq, None if r.accepted else "refused") for r in results])
        self.report.acknowledged += len(results)
        self.link.parameter_answers(t, got["answers"])
        events = [e.text for e in got["events"]]
        self.report.events += len(events)
        self.link.send_telemetry(t, got["estimate"][-1] if got["estimate"] else None,
                                 got["status"][-1] if got["status"] else None,
                                 got["command"][-1] if got["command"] else None, events)

    def _put(self, out: Outbox, payload, t: float, seq: int | None = None) -> None:
        out.put(payload, t_publish=t, seq=seq)
        self._published[type(payload).__name__] += 1

    # --- the control node's parameter table --------------------------------------------------
    def _fetch_table_when_control_appears(self, t: float) -> None:
        """Ask on each appearance of the control node, and again every few seconds until a table came."""
        assert self._watcher is not None  # configured
        alive = self._watcher.is_alive(self.control_node)
        if alive and (not self._control_seen or (not self.report.parameter_tables and t - self._asked_t > _RETRY_S)):
            self._asked_t = t
            self.request_table()
        self._control_seen = alive

    def request_table(self) -> None:
        """Ask the control node's queryable for its table (the answer arrives on a Zenoh thread)."""
        def on_reply(reply) -> None:
            ok = reply.ok
            if ok is not None:
                with self._lock:
                    self._tables.append(ok.payload.to_bytes())

        self.session.get(keys.control_parameters(self.vehicle_id), on_reply, timeout=2.0)

    def _take_tables(self) -> None:
        with self._lock:
            tables, self._tables = self._tables, []
        for data in tables:
            try:
                self.link.set_parameters(cast(list[ParameterLike], decode_table(data)))  # ParamValue: duck-typed
            except (ContractError, ValueError):
                self.report.parameter_table_errors += 1
                continue
            self.report.parameter_tables += 1

    # --- report ------------------------------------------------------------------------------
    def finish_report(self) -> LinkReport:
        r = self.report
        r.published = dict(self._published)
        r.link_drops = dict(self.link.drops)
        r.link_stats = dict(self.link.stats)
        r.dropped_inputs = self._mailbox.dropped() if self._mailbox is not None else {}
        lg = self.link.tlog
        if lg is not None:
            r.tlog = {"path": str(lg.path), "received": lg.received, "sent": lg.sent,
                      "foreign_not_logged": lg.foreign_not_logged, "errors": lg.errors, "error": lg.error or None}
        return r
