"""The operator link in the control loop: a control core with a ground station attached.

:class:`OperatorSession` wraps a control core (anything with ``update(t, dt, inputs) -> TickOutput``,
``arm()``, ``disarm()``) and an :class:`~drivers.mavlink.operator_link.OperatorLink`. Each tick::

    poll = link.poll(t)                                  # what the GCS sent since the last tick
    out = core.update(t, dt, inputs + poll)              # mode logic, control, allocation
    link.acknowledge(t, out.request_results)             # COMMAND_ACK with the tick's verdicts
    link.send_telemetry(t, out.estimate, out.status, out.command, out.events)

so a loop that calls ``core.update`` every tick (the control node, the real-time runner of
:mod:`rov_hil_app.jobs.operator`) gets the operator link by being handed the session instead of the
core. Everything else (``armed``, ``controller``, ``counters``, ``last``, ...) is the core's. The
loop adds its own timing to the status only after the tick, so the status the link sends carries
the nominal period and the time from poll to allocation: SYS_STATUS reports that load.

The core is duck-typed: drivers may use only the contract side of ``rov_hil``. The
ModeMachine-equipped core and the parameter table are assembled on the core's side
(:func:`rov_hil_app.jobs.operator.make_operator_session`).
"""

from __future__ import annotations

import dataclasses
import time

from drivers.mavlink.operator_link import OperatorLink, PollResult
from rov_hil.contract.messages import OperatorRequest


class OperatorSession:
    """A control core with the operator link polled before and answered after each tick.

    Parameters
    ----------
    core : object
        ``update(t, dt, inputs) -> TickOutput`` with ``request_results``, ``events``,
        ``estimate``, ``status`` and ``command``; ``arm()``; ``disarm()``. Runs a mode machine
        (otherwise requests are never answered and the link acknowledges them FAILED).
    link : OperatorLink
        Opened by :meth:`open` (or already open); closed by :meth:`close`.

    Attributes
    ----------
    last_poll : PollResult or None
        What the link delivered at the last tick (for recorders and tests).
    """

    def __init__(self, core, link: OperatorLink):
        self.core = core
        self.link = link
        self.last_poll: PollResult | None = None
        self._local: list[int] = []  # ARM / DISARM asked for locally, for the next tick
        self._local_seq = 0

    # --- lifecycle ---------------------------------------------------------------------------
    def open(self) -> "OperatorSession":
        """Open the link's transport (idempotent)."""
        self.link.open()
        return self

    def close(self) -> None:
        """Close the link's transport. The core is left as it is."""
        self.link.close()

    def __enter__(self) -> "OperatorSession":
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    # --- the core's interface ------------------------------------------------------------------
    def update(self, t: float, dt: float, inputs):
        """One tick at time ``t`` [s] with period ``dt`` [s]: poll, core, acknowledge, telemetry.

        ``inputs`` is not modified: a copy carries the operator's stick input and requests
        (appended after any the loop already had, local :meth:`arm` / :meth:`disarm` requests
        before the link's), the newest external setpoint, and the time of the newest
        allow-listed GCS heartbeat (the later of the loop's and the link's).
        """
        w0 = time.perf_counter()
        poll = self.link.poll(t)
        self.last_poll = poll
        local = []
        for kind in self._local:
            self._local_seq += 1
            local.append(OperatorRequest(seq=self._local_seq, t_sample=t, t_publish=t, kind=kind,
                                         source=self.link.settings.sysid))
        self._local = []
        hb = inputs.gcs_heartbeat_t
        if poll.gcs_heartbeat_t is not None:
            hb = poll.gcs_heartbeat_t if hb is None else max(hb, poll.gcs_heartbeat_t)
        merged = dataclasses.replace(
            inputs,
            operator_input=list(inputs.operator_input) + list(poll.inputs),
            operator_requests=list(inputs.operator_requests) + local + list(poll.requests),
            setpoint=poll.setpoint if poll.setpoint is not None else inputs.setpoint,
            gcs_heartbeat_t=hb,
        )
        out = self.core.update(t, dt, merged)
        status = out.status
        if status is not None and not status.period > 0:
            # the loop adds its own timing to the status after this tick; SYS_STATUS.load is then
            # this tick's poll-to-allocation time over the nominal period
            status = dataclasses.replace(status, period=float(dt), compute=time.perf_counter() - w0)
        self.link.acknowledge(t, out.request_results)
        self.link.send_telemetry(t, out.estimate, status, out.command, out.events)
        return out

    def arm(self) -> None:
        """Arm locally: the core's ``arm()``, and with a mode machine a local ARM request.

        The request (source = the vehicle's own sysid, which the mode machine accepts as the
        local CLI) goes to the next tick and passes the same checks as a GCS's.
        """
        self.core.arm()
        self._queue(OperatorRequest.ARM)

    def disarm(self) -> None:
        """Disarm locally: the core's ``disarm()``, and with a mode machine a local DISARM request
        for the next tick (the mode machine would otherwise re-arm the core on that tick)."""
        self.core.disarm()
        self._queue(OperatorRequest.DISARM)

    def _queue(self, kind: int) -> None:
        if getattr(self.core, "modes", None) is not None:
            self._local.append(kind)

    def __getattr__(self, name):
        # only called for attributes the session does not have: armed, controller, counters, ...
        if name == "core":  # not yet set (copy / unpickling): no recursion
            raise AttributeError(name)
        return getattr(self.core, name)
