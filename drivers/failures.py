"""The failure policy of every driver: bad input is dropped and counted by reason, never raised.

Only opening a bus can fail loudly (:class:`BusUnavailable`); everything at run time — malformed
frames and packets, I/O errors, commands that cannot be sent — ends up in a driver's
:class:`DropCounter`, which the loop publishes as health.
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Mapping

log = logging.getLogger(__name__)


class BusUnavailable(ConnectionError):
    """A bus could not be opened (missing interface, device or permission); the message names it."""


class DropCounter(Counter):
    """Dropped inputs by reason (``"crc"``, ``"toggle"``, ``"unknown_dtid"``, ...)."""

    def drop(self, reason: str, n: int = 1) -> None:
        """Count ``n`` inputs dropped for ``reason`` (the first of each reason is logged, INFO)."""
        if reason not in self:
            log.info("dropped input: %s (the first; later ones are counted)", reason)
        self[reason] += n

    @property
    def total(self) -> int:  # type: ignore[override]  # a count (drops.total), not Counter's total() method
        """All drops of every reason."""
        return sum(self.values())

    def since(self, before: Mapping[str, int]) -> dict[str, int]:
        """Counts added since the snapshot ``before`` (a ``dict(counter)`` taken earlier)."""
        return {k: v - before.get(k, 0) for k, v in self.items() if v != before.get(k, 0)}
