"""Liveliness tokens ``rov/{v}/alive/<node>`` and a watcher over them.

A node declares :class:`AliveToken` once its subscribers are declared, so a peer that sees the token
also knows the node is listening. The token lives as long as the node's session: a clean shutdown
undeclares it, and a killed process loses it as soon as its TCP link drops (Zenoh's link lease bounds
the case where the link stays half-open).

:class:`LivelinessWatcher` follows every token of one vehicle. Its callback only updates a set under
a lock; waiting for a node to appear or disappear happens on the caller's thread, bounded by a
timeout.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass

import zenoh

from rov_hil.contract import keys


class AliveToken:
    """The liveliness token of one node (a context manager)."""

    def __init__(self, session: zenoh.Session, vehicle: str, node: str):
        self.key = keys.alive(vehicle, node)
        self._token: zenoh.LivelinessToken | None = session.liveliness().declare_token(self.key)

    def close(self) -> None:
        """Undeclare the token (idempotent)."""
        if self._token is not None:
            self._token.undeclare()
            self._token = None

    def __enter__(self) -> "AliveToken":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


@dataclass(frozen=True)
class LivelinessEvent:
    """A node appeared (``alive=True``) or disappeared."""

    node: str
    alive: bool
    t: float  # [s] time.monotonic() when the watcher saw it (diagnostics only)


class LivelinessWatcher:
    """The set of live nodes of one vehicle.

    Parameters
    ----------
    session : zenoh.Session
    vehicle : str
    history : int
        How many appear/disappear events to keep for :attr:`events`.
    """

    def __init__(self, session: zenoh.Session, vehicle: str, *, history: int = 64):
        self._prefix = keys.alive_all(vehicle)[:-1]  # "rov/<v>/alive/"
        self._alive: set[str] = set()
        self._events: deque[LivelinessEvent] = deque(maxlen=history)
        self._changed = threading.Condition()
        self._seen: set[str] = set()  # nodes gone() has seen alive
        self._fault: Exception | None = None
        self._sub: zenoh.Subscriber | None = session.liveliness().declare_subscriber(
            keys.alive_all(vehicle), self._on_sample, history=True)

    def _on_sample(self, sample) -> None:
        try:
            key = str(sample.key_expr)
            node = key[len(self._prefix):] if key.startswith(self._prefix) else key
            alive = sample.kind == zenoh.SampleKind.PUT
            with self._changed:
                if alive:
                    self._alive.add(node)
                else:
                    self._alive.discard(node)
                self._events.append(LivelinessEvent(node, alive, time.monotonic()))
                self._changed.notify_all()
        except Exception as exc:  # noqa: BLE001 - raised by the next query, never lost
            with self._changed:
                self._fault = exc
                self._changed.notify_all()

    def _check(self) -> None:
        if self._fault is not None:
            exc, self._fault = self._fault, None
            raise RuntimeError(f"liveliness callback failed: {exc!r}") from exc

    def alive(self) -> frozenset[str]:
        """Names of the nodes whose tokens are currently live."""
        with self._changed:
            self._check()
            return frozenset(self._alive)

    def is_alive(self, node: str) -> bool:
        with self._changed:
            self._check()
            return node in self._alive

    @property
    def events(self) -> list[LivelinessEvent]:
        """The most recent appear/disappear events, oldest first."""
        with self._changed:
            return list(self._events)

    def gone(self, node: str) -> bool:
        """Whether ``node`` has been seen alive (now, or in the events since it came and went between
        two calls) and its token is gone now: the stop condition of a node that follows a peer."""
        if self.is_alive(node):
            self._seen.add(node)
            return False
        if node not in self._seen and any(e.node == node and e.alive for e in self.events):
            self._seen.add(node)
        return node in self._seen

    def wait_for(self, node: str, timeout: float) -> bool:
        """Block until ``node`` is alive or ``timeout`` [s] passes; returns whether it is alive."""
        with self._changed:
            ok = self._changed.wait_for(lambda: node in self._alive or self._fault is not None, timeout)
            self._check()
            return ok and node in self._alive

    def wait_gone(self, node: str, timeout: float) -> bool:
        """Block until ``node`` is not alive or ``timeout`` [s] passes; returns whether it is gone."""
        with self._changed:
            ok = self._changed.wait_for(lambda: node not in self._alive or self._fault is not None, timeout)
            self._check()
            return ok and node not in self._alive

    def close(self) -> None:
        """Undeclare the subscriber (idempotent)."""
        if self._sub is not None:
            self._sub.undeclare()
            self._sub = None

    def __enter__(self) -> "LivelinessWatcher":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
