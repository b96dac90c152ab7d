"""The managed lifecycle of every node and bus driver, defined once (ros2_control's).

::

    unconfigured --configure--> inactive --activate--> active
         active --deactivate--> inactive;  any --shutdown--> finalized

A subclass implements what each transition does (``on_configure``, ``on_activate``,
``on_deactivate``, ``on_shutdown``); the base checks the order and keeps :attr:`Lifecycle.state`.
Repeating a transition that already happened is a no-op (a loop may be handed hardware that is
already configured); a transition out of order raises :class:`LifecycleError`. ``deactivate`` runs
only from active and ``shutdown`` deactivates first, so "neutral last" holds however a node ends.
"""

from __future__ import annotations

import threading
from typing import Any, Callable

UNCONFIGURED, INACTIVE, ACTIVE, FINALIZED = "unconfigured", "inactive", "active", "finalized"


class LifecycleError(RuntimeError):
    """A transition asked for in a state it cannot start from (a bug of the caller)."""


class Lifecycle:
    """Base of the nodes and bus drivers (module docstring). Use as a context manager:
    ``with node:`` configures, and shuts down on the way out."""

    state: str = UNCONFIGURED

    # --- what subclasses implement ------------------------------------------------------------
    def on_configure(self) -> None:
        """Open what the object owns (sockets, buses, subscribers, publishers)."""

    def on_activate(self) -> None:
        """Outputs on."""

    def on_deactivate(self, *args, **kwargs) -> None:
        """Outputs off (the bus drivers and nodes send neutral here)."""

    def on_shutdown(self) -> None:
        """Close everything; called once, after ``on_deactivate`` if the object was active."""

    # --- the transitions ------------------------------------------------------------------------
    def _require(self, transition: str, *allowed: str) -> None:
        if self.state not in allowed:
            raise LifecycleError(f"{type(self).__name__}.{transition}() in state {self.state}")

    def configure(self) -> None:
        if self.state in (INACTIVE, ACTIVE):
            return
        self._require("configure", UNCONFIGURED)
        self.on_configure()
        self.state = INACTIVE

    def activate(self) -> None:
        if self.state == ACTIVE:
            return
        self._require("activate", INACTIVE)
        self.on_activate()
        self.state = ACTIVE

    def deactivate(self, *args, **kwargs) -> None:
        if self.state != ACTIVE:
            return
        try:
            self.on_deactivate(*args, **kwargs)
        finally:
            self.state = INACTIVE

    def shutdown(self) -> None:
        if self.state == FINALIZED:
            return
        try:
            self.deactivate()
        finally:
            try:
                self.on_shutdown()
            finally:
                self.state = FINALIZED

    def __enter__(self):
        self.configure()
        return self

    def __exit__(self, *exc) -> None:
        self.shutdown()


class ServingNode(Lifecycle):
    """A node whose loop is ``step()`` until stopped or a time has come (the driver and link nodes).

    Subclasses provide ``step()`` (one bounded pass), ``now()`` (their time base), ``report``
    (with ``stop_reason``) and ``finish_report()``.
    """

    report: Any  # a report dataclass with ``stop_reason``
    now: Callable[[], float]  # [s] the node's time base

    def step(self) -> None:
        raise NotImplementedError

    def finish_report(self) -> Any:
        raise NotImplementedError

    def request_stop(self, reason: str = "stop_requested") -> None:
        """Ask :meth:`run` to return after the current pass (safe from signal handlers and threads);
        ``reason`` becomes the report's ``stop_reason`` (the first one given wins)."""
        self.__dict__.setdefault("_stop_reason", reason)
        self._stop_requested().set()

    def _stop_requested(self) -> threading.Event:
        return self.__dict__.setdefault("_stop_event", threading.Event())  # made on first use, kept

    def run(self, until: float | None = None):
        """Serve until :meth:`request_stop` or, if given, time ``until`` [s] on the node's base."""
        if self.state != ACTIVE:
            raise LifecycleError(f"run() in state {self.state}")
        stop = self._stop_requested()
        reason = None
        while not stop.is_set():
            if until is not None and self.now() >= until:
                reason = "duration"
                break
            self.step()
        self.report.stop_reason = reason or self.__dict__.get("_stop_reason", "stop_requested")
        return self.finish_report()


def close_all(owner, *names: str) -> None:
    """Close and forget the attributes ``names`` of ``owner`` that are set (subscribers, tokens, ...)."""
    for name in names:
        obj = getattr(owner, name)
        if obj is not None:
            obj.close()
            setattr(owner, name, None)
