"""ROS 1 serialization of the flight log's numeric records: one ``struct.pack`` a message.

The project's numeric channels (estimate, status, thruster command, reference, loop timing,
truth) are written in ROS 1's message serialization with a ``ros1msg`` schema: MCAP's ``ros1``
message encoding, one of the MCAP format's well-known ones. It is little-endian, the fields in their declared
order, without padding, and a fixed-length array (``float64[6] eta``) has no length prefix. Every
field of these records is a number or a fixed-length array of numbers, so a record is one
:class:`struct.Struct` that follows from its schema, and a message costs one ``pack`` of its
numbers, where JSON needed the shortest round-trip text of each of them (``repr``: some 140 a tick,
most of what the writer thread cost). The schema's comments carry each field's unit and purpose
(the contract's field descriptions), so a reader sees them beside the field.

Binary numbers need no special case for NaN and infinities; :meth:`Record.unpack` reads a
non-finite number back as None, as a JSON log has them (JSON has no NaN). A value that does not
fit its record (an array of another length, a float where the schema has an integer, an integer
out of its range) makes :meth:`Record.pack` return None: the caller decides what to write instead.
:func:`parse_schema` reads back the subset of the schema language written here (numeric types,
fixed-length arrays, comments).
"""

from __future__ import annotations

import math
import re
import struct
from dataclasses import dataclass, field

import numpy as np

SCHEMA_ENCODING = "ros1msg"
MESSAGE_ENCODING = "ros1"
PACKAGE = "rov_hil"  # ROS 1 names a message type package/Type
MAX_COUNT = 4096  # [-] longest fixed-length array a schema may declare (ours have at most 8)
_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]*\Z")  # a ROS 1 field name

#: ROS 1 numeric type → struct code (bool is left out: struct packs any object as its truth value)
TYPE_CODES = {"float64": "d", "float32": "f", "int8": "b", "uint8": "B", "int16": "h", "uint16": "H",
              "int32": "i", "uint32": "I", "int64": "q", "uint64": "Q"}
#: struct code → ROS 1 type (the contract's payloads declare their fields by struct code)
CODE_TYPES = {code: name for name, code in TYPE_CODES.items()}


@dataclass(frozen=True)
class Field:
    """One field: a number (``count`` 0) or a fixed-length array of ``count`` numbers."""

    name: str
    type: str  # a key of TYPE_CODES
    count: int = 0
    doc: str = ""

    def __post_init__(self):
        if self.type not in TYPE_CODES:
            raise ValueError(f"field {self.name!r}: type {self.type!r} is not one of {', '.join(TYPE_CODES)}")
        if not _NAME.match(self.name) or not 0 <= self.count <= MAX_COUNT:
            raise ValueError(f"field {self.name!r}[{self.count}]: not a ROS 1 field name, or not a length "
                             f"in 0..{MAX_COUNT}")


@dataclass(frozen=True)
class Record:
    """A message type whose fields are numbers and fixed-length arrays of numbers.

    Attributes
    ----------
    name : str
        The schema's name, ``rov_hil/<Type>``.
    fields : tuple of Field
        In serialization order.
    doc : str
        What a message is (the schema's first line, a comment).
    """

    name: str
    fields: tuple[Field, ...]
    doc: str = field(default="", compare=False)
    _struct: struct.Struct = field(init=False, repr=False, compare=False)
    _counts: tuple[int, ...] = field(init=False, repr=False, compare=False)
    _floats: tuple[bool, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        fmt = "<" + "".join(f"{max(f.count, 1)}{TYPE_CODES[f.type]}" for f in self.fields)
        object.__setattr__(self, "_struct", struct.Struct(fmt))
        object.__setattr__(self, "_counts", tuple(f.count for f in self.fields))
        flags = []
        for f in self.fields:
            flags += [TYPE_CODES[f.type] in "df"] * max(f.count, 1)
        object.__setattr__(self, "_floats", tuple(flags))

    @property
    def size(self) -> int:
        """[bytes] of every message of this type."""
        return self._struct.size

    def schema_text(self) -> str:
        """The ``ros1msg`` schema: a comment line with :attr:`doc`, then one ``type[n] name  # doc``
        line per field."""
        lines = [f"# {' '.join(self.doc.split())}"] if self.doc else []
        for f in self.fields:
            decl = f"{f.type}[{f.count}] {f.name}" if f.count else f"{f.type} {f.name}"
            lines.append(f"{decl}  # {f.doc}" if f.doc else decl)
        return "\n".join(lines) + "\n"

    def pack(self, values: tuple) -> bytes | None:
        """The message of ``values`` (one per field, an array as a 1-D array or sequence); None if a
        value does not fit its field (module docstring)."""
        numbers: list = []
        append, extend = numbers.append, numbers.extend
        try:
            for n, v in zip(self._counts, values, strict=True):
                if n == 0:
                    append(v)
                    continue
                items = v.tolist() if type(v) is np.ndarray else list(v)
                if len(items) != n:
                    return None
                extend(items)
            return self._struct.pack(*numbers)
        except (struct.error, TypeError, ValueError, OverflowError):  # a list per row, None, a float for an int, ...
            return None

    def unpack(self, data: bytes) -> dict:
        """The message as a dict (arrays as lists, non-finite numbers as None).

        Raises
        ------
        ValueError
            If ``data`` is not a message of this size.
        """
        if len(data) != self._struct.size:
            raise ValueError(f"{self.name}: message of {len(data)} bytes, the schema's are {self._struct.size}")
        values = [None if flt and not math.isfinite(x) else x
                  for x, flt in zip(self._struct.unpack(data), self._floats)]
        row: dict = {}
        i = 0
        for f in self.fields:
            if f.count == 0:
                row[f.name] = values[i]
                i += 1
            else:
                row[f.name] = values[i:i + f.count]
                i += f.count
        return row

    def describe(self) -> dict:
        """The schema as the reader reports it: title and, per field, its type and description
        (the shape of a JSON Schema's ``properties``)."""
        properties = {f.name: {"type": f"{f.type}[{f.count}]" if f.count else f.type, "description": f.doc}
                      for f in self.fields}
        return {"title": self.name, "encoding": SCHEMA_ENCODING, "description": self.doc, "properties": properties}


def parse_schema(name: str, text: str) -> Record:
    """The :class:`Record` of a ``ros1msg`` schema written by :meth:`Record.schema_text`.

    Raises
    ------
    ValueError
        For a line outside that subset (a variable-length array, a string, a nested message, a
        constant, an array longer than :data:`MAX_COUNT`).
    """
    fields: list[Field] = []
    about = ""
    for raw in text.splitlines():
        decl, _, doc = raw.partition("#")
        decl = decl.strip()
        if not decl:
            if not fields and not about:
                about = doc.strip()  # the first comment line, before any field: what a message is
            continue
        parts = decl.split()
        if len(parts) != 2 or "=" in decl:
            raise ValueError(f"{name}: cannot read schema line {raw!r}")
        typ, fname = parts
        count = 0
        if typ.endswith("]"):
            typ, _, n = typ[:-1].partition("[")
            if not n.isdigit() or int(n) < 1:
                raise ValueError(f"{name}: {raw!r} is not a fixed-length array")
            count = int(n)
        fields.append(Field(fname, typ, count, doc.strip()))
    return Record(name, tuple(fields), about)
