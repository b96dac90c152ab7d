"""What the operator link refuses, and how often it says so.

Two pieces of the operator link's policy (:mod:`drivers.mavlink.operator_link` applies them):

* :class:`ParameterPolicy` — which parameters a ground station may not set. Failsafe parameters
  (:func:`rov_hil.contract.parameters.is_failsafe_parameter`, the ``FS_*`` names) are read-only
  when signing is off unless the configuration says otherwise: without signing any sender that
  uses an allow-listed system id could otherwise switch the failsafes off.
* :class:`RefusalLimiter` — one token bucket for every refusal the link sends (COMMAND_ACK that
  is not ACCEPTED, PARAM_VALUE of a refused PARAM_SET, STATUSTEXT with a reason). A refusal is
  never free output: a flood of refused requests costs at most ``burst`` refusals at once and
  ``rate_hz`` per second after that, whatever arrives. Refusals to a sender that is not
  authenticated or not allow-listed (they go to the address the packet came from, which may be
  forged) are also spaced per sender.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass
from typing import Hashable

from rov_hil.contract.parameters import NAME_MAX, is_failsafe_parameter
from rov_hil.errors import ConfigError

def check_read_only_names(names) -> tuple[str, ...]:
    """``read_only_parameters`` as a tuple: names of 1..16 ASCII characters, or a prefix ending in ``*``.

    Raises
    ------
    ConfigError
        Naming the first bad entry.
    """
    if isinstance(names, str) or not all(isinstance(n, str) for n in names):
        raise ConfigError(f"operator.read_only_parameters must be a list of parameter names, got {names!r}")
    for n in names:
        stem = n[:-1] if n.endswith("*") else n
        if (not stem and n != "*") or len(stem) > NAME_MAX or not stem.isascii() or "*" in stem:
            raise ConfigError(f"operator.read_only_parameters: {n!r} is not a parameter name of 1..{NAME_MAX} "
                              "ASCII characters or a prefix ending in '*'")
    return tuple(names)


@dataclass(frozen=True)
class ParameterPolicy:
    """Which PARAM_SET names the link refuses, and why.

    Parameters
    ----------
    read_only : tuple of str
        Names, or prefixes ending in ``*`` (``"ASMC_*"``; ``"*"`` is every parameter).
    failsafe_read_only : bool
        The failsafe parameters are read-only too.
    signing : bool
        Signing is on (only changes the reason given).
    """

    read_only: tuple[str, ...] = ()
    failsafe_read_only: bool = True
    signing: bool = False

    def refusal(self, name: str) -> str | None:
        """Why ``name`` may not be set over the link, or None if it may."""
        for pattern in self.read_only:
            if name == pattern or (pattern.endswith("*") and name.startswith(pattern[:-1])):
                return "read-only by config"
        if self.failsafe_read_only and is_failsafe_parameter(name):
            return "read-only by config" if self.signing else "read-only, signing off"
        return None


class RefusalLimiter:
    """One token bucket for all refusals, plus a minimum spacing per sender where one is named.

    Parameters
    ----------
    rate_hz : float
        [1/s] refusals granted per second once the burst is spent.
    burst : int
        [-] refusals granted at once (bucket size); the bucket starts full.
    sender_interval_s : float
        [s] least time between two refusals to the same named sender.
    max_senders : int
        [-] senders remembered for the spacing (the oldest is forgotten first), so a flood from
        many addresses costs bounded memory; the bucket bounds what they get.

    Attributes
    ----------
    granted, suppressed : int
        Refusals let through / held back (counted, never queued).
    """

    def __init__(self, rate_hz: float, burst: int, sender_interval_s: float = 1.0, max_senders: int = 64):
        if not (math.isfinite(rate_hz) and rate_hz > 0) or burst < 1:
            raise ValueError(f"refusal limiter needs rate_hz > 0 and burst ≥ 1, got {rate_hz!r}, {burst!r}")
        self.rate_hz, self.burst = float(rate_hz), int(burst)
        self.sender_interval_s, self.max_senders = float(sender_interval_s), int(max_senders)
        self._tokens = float(burst)
        self._t: float | None = None
        self._senders: OrderedDict = OrderedDict()  # sender -> t of its last refusal
        self.granted = 0
        self.suppressed = 0

    def allow(self, t: float, sender: Hashable | None = None) -> bool:
        """May a refusal go out at ``t`` [s] (to ``sender``, if named)? Takes a token if so."""
        if self._t is not None and t > self._t:
            self._tokens = min(float(self.burst), self._tokens + (t - self._t) * self.rate_hz)
        self._t = t if self._t is None else max(self._t, t)
        last = self._senders.get(sender) if sender is not None else None
        if self._tokens < 1.0 or (last is not None and t - last < self.sender_interval_s):
            self.suppressed += 1
            return False
        self._tokens -= 1.0
        if sender is not None:
            self._senders[sender] = t
            self._senders.move_to_end(sender)
            while len(self._senders) > self.max_senders:
                self._senders.popitem(last=False)
        self.granted += 1
        return True
