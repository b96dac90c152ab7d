"""Tunable parameters: one entry, the rule of a set, and the table as it travels on the contract.

The control node owns the table (controller gains, failsafe and stick settings); the operator link
serves it to ground stations with MAVLink's parameter protocol. An entry is a real number (sent as
REAL32) or an integer (a code or a count, ``integer=True``: sent as INT32, as ArduPilot types its
enum parameters). One rule decides a set wherever the table lives (:func:`set_parameter`): the
value must be finite, whole for an integer entry, and within the entry's range as float32 compares
it, and the entry's ``apply`` may refuse it by raising. An accepted value is kept as float32, the
value a ground station reads back.

On Zenoh the table is the concatenation of :class:`~rov_hil.contract.messages.ParamValue`
payloads (:func:`encode_table`, :func:`decode_table`), the answer of the control node's
``control/parameters`` queryable.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Iterable, Sequence, cast

import numpy as np

from rov_hil.contract.messages import ParamSet, ParamValue, decode
from rov_hil.errors import ContractError

NAME_MAX = 16  # [characters] MAVLink param_id
#: Name prefix of the failsafe parameters (ArduPilot's: FS_GCS_ENABLE, FS_PILOT_TIMEOUT, ...)
FAILSAFE_PREFIX = "FS_"


@dataclass
class TunableParameter:
    """One entry of the parameter table (name, value, range, apply; ``integer``: whole numbers only)."""

    name: str
    value: float
    min: float
    max: float
    apply: Callable[[float], None] | None = None
    description: str = ""
    integer: bool = False


def f32(x: float) -> float:
    """``x`` rounded to float32, as MAVLink carries parameter values."""
    return float(np.float32(x))


def is_failsafe_parameter(name: str) -> bool:
    """Is ``name`` a failsafe setting (action, timeout, streak of a failsafe)?"""
    return str(name).startswith(FAILSAFE_PREFIX)


def check_table(parameters: Iterable[TunableParameter]) -> list[TunableParameter]:
    """The entries as a list, each name unique ASCII of 1..16 characters, each value in its range.

    Raises
    ------
    ValueError
        Naming the first bad entry.
    """
    out, seen = [], set()
    for p in parameters:
        name = str(p.name)
        if not name or len(name) > NAME_MAX or not name.isascii() or name in seen:
            raise ValueError(f"parameter name {name!r} must be unique ASCII of 1..{NAME_MAX} characters")
        lo, hi, v = float(p.min), float(p.max), float(p.value)
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= v <= hi):
            raise ValueError(f"parameter {name}: value {v} outside [{lo}, {hi}]")
        seen.add(name)
        out.append(p)
    return out


def set_parameter(p: TunableParameter, value: float) -> str | None:
    """Apply ``value`` to ``p`` if it may be: None when applied, else why not (``p`` unchanged)."""
    v = float(value)
    if not math.isfinite(v):
        return "not a finite number"
    if p.integer and v != int(v):
        return f"must be a whole number, got {v:g}"
    if v < f32(p.min) or v > f32(p.max):
        return f"outside [{p.min:g}, {p.max:g}]"
    if p.apply is not None:
        try:
            p.apply(v)
        except (ValueError, TypeError, ArithmeticError) as exc:
            return str(exc) or type(exc).__name__
    p.value = f32(v)
    return None


class ParameterTable:
    """The control node's live table: answers :class:`ParamSet` requests with :class:`ParamValue`.

    Parameters
    ----------
    parameters : iterable of TunableParameter
        Checked by :func:`check_table`.
    """

    def __init__(self, parameters: Iterable[TunableParameter]):
        self.entries = check_table(parameters)
        self._by_name = {p.name: p for p in self.entries}
        self.sets = 0  # set requests answered
        self.refused = 0  # of them refused (unknown name, out of range, apply refused)

    def __len__(self) -> int:
        return len(self.entries)

    def entry(self, p: TunableParameter, t: float = 0.0, accepted: bool = True, reason: str = "") -> ParamValue:
        return ParamValue(t_sample=t, name=p.name, value=float(p.value), min=float(p.min), max=float(p.max),
                          accepted=int(accepted), reason=reason, integer=int(bool(p.integer)))

    def set(self, request: ParamSet, t: float) -> ParamValue:
        """Apply one request at ``t`` [s]; the answer carries the value in force and any refusal."""
        self.sets += 1
        p = self._by_name.get(request.name)
        if p is None:
            self.refused += 1
            return ParamValue(t_sample=t, name=request.name, accepted=0, reason="unknown parameter")
        reason = set_parameter(p, request.value)
        if reason is not None:
            self.refused += 1
        return self.entry(p, t, reason is None, reason or "")

    def describe(self) -> list[ParamValue]:
        """Every entry with its value now, in table order."""
        return [self.entry(p) for p in self.entries]


def encode_table(values: Sequence[ParamValue]) -> bytes:
    """The table as one byte string (the ``control/parameters`` reply)."""
    return b"".join(v.encode() for v in values)


def decode_table(data: bytes | bytearray | memoryview) -> list[ParamValue]:
    """Split and decode a table reply.

    Raises
    ------
    ContractError
        If the length is not a whole number of entries or an entry does not decode.
    """
    data = bytes(data)
    n = ParamValue.size()
    if len(data) % n:
        raise ContractError(f"parameter table of {len(data)} bytes is not a whole number of {n}-byte entries")
    return [cast(ParamValue, decode(data[i:i + n], ParamValue)) for i in range(0, len(data), n)]
