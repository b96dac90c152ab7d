"""Live view: the flight log's channels served over Foxglove's WebSocket protocol, as the loop runs.

Foxglove (*Open connection* → *Foxglove WebSocket*, ``ws://127.0.0.1:8765``) shows the vehicle in
its 3D panel (``/tf/*``, :mod:`rov_hil.runtime.foxglove_messages`), the events in its Log panel
(``/log``) and plots any field of the project's channels (``/control/status.rho[0]``), the same
messages the flight recorder writes. The server is foxglove-sdk's (``foxglove.start_server``, the
``live`` extra), bound to loopback unless told otherwise; the package is imported only when a live
view is asked for.

The loop never waits for it: the flight recorder's writer thread publishes each message after
writing it (:class:`~rov_hil.runtime.recorder.FlightRecorder`, ``live=``), so a tick costs the loop
what it cost before, the queue between them is the recorder's bounded one (a full queue drops the
tick, counted in ``FlightRecorder.dropped``), and a slow client loses the oldest messages of its
own send buffer in the server (``backlog`` messages per client) rather than slowing anyone down.
The server's threads run with normal scheduling whatever the process's real-time settings
(:mod:`rov_hil.runtime.realtime` gives every thread of a node SCHED_FIFO above its loop, and new
threads inherit it): a viewer is best effort and must never preempt the loop.
"""

from __future__ import annotations

import os
import threading

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
BACKLOG = 1024  # [-] messages buffered per client before the server drops its oldest


class LiveViewError(OSError):
    """The live view cannot start: the address cannot be bound (a port in use), or foxglove-sdk is
    not installed. Either is the user's to fix (``rov-hil`` exits with code 2)."""


def parse_address(text: str) -> tuple[str, int]:
    """``[HOST:]PORT`` → (host, port); the host defaults to loopback, port 0 picks a free one.

    Raises
    ------
    ValueError
        For anything else (a port outside 0..65535, an empty host).
    """
    host, sep, port = str(text).strip().rpartition(":")
    if not sep:
        host = DEFAULT_HOST
    host = host.strip("[]")  # [::1]:8765
    try:
        number = int(port)
    except ValueError:
        raise ValueError(f"--foxglove {text!r}: expected [HOST:]PORT, e.g. 8765 or 127.0.0.1:8765") from None
    if not 0 <= number <= 65535 or not host:
        raise ValueError(f"--foxglove {text!r}: expected [HOST:]PORT with PORT in 0..65535")
    return host, number


def _foxglove():
    try:
        import foxglove  # noqa: PLC0415 - optional: only a live view needs it
    except ImportError as exc:
        raise LiveViewError("the live view (--foxglove) needs the foxglove-sdk package: "
                            "pip install 'rov_hil[live]'") from exc
    return foxglove


def _in_normal_thread(fn):
    """``fn()`` in a new thread that first drops to SCHED_OTHER, so that the threads ``fn`` starts
    (the server's) inherit normal scheduling; its result, or its exception raised here."""
    box: dict = {}

    def run():
        try:
            if hasattr(os, "sched_setscheduler") and hasattr(os, "SCHED_OTHER"):
                try:  # lowering one's own priority is always permitted
                    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
                except OSError:
                    pass
            box["value"] = fn()
        except BaseException as exc:  # noqa: BLE001 - raised in the caller's thread
            box["error"] = exc

    th = threading.Thread(target=run, name="live-view-start")
    th.start()
    th.join()
    if "error" in box:
        raise box["error"]
    return box["value"]


class LiveView:
    """A Foxglove WebSocket server with one channel per topic of the flight log.

    Parameters
    ----------
    host, port : str, int
        Where to listen (port 0: a free port, read back from :attr:`port`).
    name : str
        Server name shown to clients.
    backlog : int
        Messages buffered per client (the oldest is dropped beyond it).

    Raises
    ------
    LiveViewError
        If foxglove-sdk is not installed or the server cannot start (a port in use).
    """

    def __init__(self, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, *, name: str = "rov_hil",
                 backlog: int = BACKLOG):
        fg = _foxglove()
        self._fg = fg
        self._context = fg.Context()  # our channels only, not the SDK's global ones
        try:
            self._server = _in_normal_thread(lambda: fg.start_server(
                name=name, host=host, port=int(port), context=self._context, message_backlog_size=int(backlog)))
        except Exception as exc:  # noqa: BLE001 - the SDK raises its own error types
            raise LiveViewError(f"the live view cannot listen on {host}:{port}: {exc}") from exc
        self.host = host
        self.port = int(self._server.port)
        self._channels: dict = {}
        self.published = 0  # messages handed to the server
        self.errors = 0  # messages the SDK refused (never raised into the writer)
        self.last_error = ""
        self._closed = False

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def advertise(self, topic: str, spec) -> None:
        """A channel on ``topic`` as the flight log has it (``spec``: a
        :class:`~rov_hil.runtime.recorder.ChannelSpec`, its schema and message encoding)."""
        if topic not in self._channels:
            schema = self._fg.Schema(name=spec.schema_name, encoding=spec.schema_encoding, data=spec.schema_data)
            self._channels[topic] = self._fg.Channel(topic, schema=schema, message_encoding=spec.message_encoding,
                                                     context=self._context)

    def publish(self, topic: str, log_time: int, data: bytes) -> None:
        """Send one message (already encoded) on an advertised topic; errors are counted, not raised."""
        try:
            self._channels[topic].log(data, log_time=int(log_time))
            self.published += 1
        except Exception as exc:  # noqa: BLE001 - a live view never stops the recorder
            self.errors += 1
            self.last_error = repr(exc)

    def report(self) -> dict:
        return {"url": self.url, "channels": len(self._channels), "published": self.published,
                "errors": self.errors, "last_error": self.last_error or None}

    def close(self) -> None:
        """Stop the server (once)."""
        if not self._closed:
            self._closed = True
            for ch in self._channels.values():
                ch.close()
            self._server.stop()
