"""JSON text of the flight log's JSON records, fast: a record type's key layout is built once.

The flight log's ``/control/health`` channel is JSON (its events are text; the numeric channels
are ROS 1, :mod:`rov_hil.runtime.log_ros1`), written every tick, so the recorder does not turn it
into a dict for :func:`json.dumps` each time. A :class:`Layout` is the
``%``-template of one record type (its keys, brackets and commas, one ``%s`` per number), built from
the first record; a record is then its numbers, gathered with ``ndarray.tolist`` and turned into
text by ``repr``, which is what :mod:`json` writes for a Python float or int.

The fast path only writes what :func:`dumps` would write, byte for byte: a value that is not a
finite Python float or int (NaN, a numpy scalar, a bool, a string, an array of another length or
shape) makes :func:`encode` return None, and the record is written by :func:`dumps` instead
(NaN and infinities become ``null``, JSON has none).
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

NUMBER = -1  # a Layout slot holding one number; n ≥ 0: an array of n numbers
_PLAIN = frozenset((float, int))  # the scalar types whose repr is their JSON text (bool, IntEnum, numpy's are not)


# --- the general path ----------------------------------------------------------------------------
def _finite_list(values: list) -> list:
    """``values`` with NaN/inf replaced by None (JSON has no NaN); fast when all are finite."""
    try:
        if math.isfinite(math.fsum(values)):
            return values
    except (OverflowError, ValueError):
        pass
    return [x if not isinstance(x, float) or math.isfinite(x) else None for x in values]


_FIELD_NAMES: dict[type, tuple[str, ...]] = {}


def field_names(cls: type) -> tuple[str, ...]:
    """The fields of a dataclass, in declaration order (cached)."""
    names = _FIELD_NAMES.get(cls)
    if names is None:
        names = _FIELD_NAMES[cls] = tuple(f.name for f in dataclasses.fields(cls))
    return names


def clean(v: Any) -> Any:
    """JSON-ready value: arrays → lists, numpy scalars → Python, NaN/inf → None, dataclasses → dicts."""
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, (bool, int, str)) or v is None:
        return v
    if isinstance(v, np.ndarray):
        values = v.ravel().tolist()
        return _finite_list(values) if v.dtype.kind == "f" else values
    if isinstance(v, np.generic):
        return clean(v.item())
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        return {name: clean(getattr(v, name)) for name in field_names(type(v))}
    if isinstance(v, dict):
        return {str(k): clean(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [clean(x) for x in v]
    return str(v)


def dumps(obj: Any) -> str:
    """Compact JSON text of ``clean(obj)`` (the reference every fast path is equal to)."""
    return json.dumps(clean(obj), allow_nan=False, separators=(",", ":"))


# --- the fast path -------------------------------------------------------------------------------
@dataclass(frozen=True)
class Layout:
    """The JSON text of records with fixed keys whose values are numbers or arrays of numbers.

    Attributes
    ----------
    names : tuple of str
        The keys, in order.
    slots : tuple of int
        Per key: :data:`NUMBER`, or the length of its array.
    template : str
        The record's text with ``%s`` for each number, without the closing brace (a caller may
        add members after them).
    """

    names: tuple[str, ...]
    slots: tuple[int, ...]
    template: str


def layout(names: tuple[str, ...], values: tuple) -> Layout | None:
    """The layout of records like this one; None if a value is neither a number nor a 1-D array."""
    slots: list[int] = []
    parts: list[str] = []
    for name, v in zip(names, values):
        key = json.dumps(str(name)).replace("%", "%%")
        if isinstance(v, (int, float, np.number)) and not isinstance(v, (bool, np.bool_)):
            slots.append(NUMBER)
            parts.append(f"{key}:%s")
        elif isinstance(v, np.ndarray) and v.ndim == 1:
            slots.append(len(v))
            parts.append(f"{key}:[{','.join(['%s'] * len(v))}]")
        else:
            return None
    return Layout(tuple(names), tuple(slots), "{" + ",".join(parts))


def encode(lay: Layout, values: tuple, tail: str = "") -> str | None:
    """The record's JSON text (``tail``: further members, as text, before the closing brace); None
    if a value does not fit the layout's fast path (module docstring), so that :func:`dumps` writes it."""
    numbers: list = []
    append, extend = numbers.append, numbers.extend
    try:
        for n, v in zip(lay.slots, values):
            if n == NUMBER:
                if type(v) not in _PLAIN:
                    return None
                append(v)
            else:
                if v.dtype.kind not in "fiu":  # bool, object, ... arrays: not through repr
                    return None
                items = v.tolist()
                if len(items) != n:  # another length, or not 1-D (a list per row)
                    return None
                extend(items)
        if not math.isfinite(math.fsum(numbers)):  # NaN or inf among them
            return None
    except (AttributeError, TypeError, OverflowError, ValueError):  # not an array where the layout has one, ...
        return None
    return lay.template % tuple(map(repr, numbers)) + tail + "}"
