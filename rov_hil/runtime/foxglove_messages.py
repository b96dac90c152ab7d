"""Foxglove's well-known messages of the flight log and the live view: JSON schemas and builders.

Foxglove's 3D panel draws the frames of ``foxglove.FrameTransform`` messages and its Log panel lists
``foxglove.Log`` messages, whatever topic they are on, when the channel's schema has that name and
its fields (Foxglove's published JSON schemas: ``timestamp`` ``{sec, nsec}``, ``parent_frame_id``,
``child_frame_id``, ``translation {x, y, z}``, ``rotation {x, y, z, w}``; ``timestamp``, ``level``,
``message``, ``name``, ``file``, ``line``). The messages here are JSON (``message_encoding = json``,
``jsonschema`` schemas), like the project's ``/control/health``; its numeric channels are ROS 1
(:mod:`rov_hil.runtime.log_ros1`).

Frame tree
----------
::

    world                  z up: north, west, up (the 3D panel's default display frame)
    └── ned                π about x: x north, y east, z down (the pose's frame, Fossen's {n})
        ├── base_link            the estimate η̂
        ├── base_link_truth      the simulator's true pose (simulation runs)
        └── base_link_reference  the reference η_d

The body frames are the contract's: x forward, y starboard, z down (FRD, Fossen's {b}), at the
origin of η; the transform ``ned → base_link`` is η itself: translation (x, y, z) = (N, E, D) in m,
rotation the quaternion of R_b^n(φ, θ, ψ) (ZYX Euler angles, Fossen 2021 eq. 2.18), which turns
body vectors into NED ones. ``world → ned`` is constant, so a user sees depth downwards.

Times: every message's ``timestamp`` is its log time on the wall clock (ns since the Unix epoch),
which is what Foxglove plays back by.
"""

from __future__ import annotations

import json
import math

from rov_hil.kinematics import quaternion_zyx

FRAME_WORLD = "world"
FRAME_NED = "ned"
FRAME_ESTIMATE = "base_link"
FRAME_TRUTH = "base_link_truth"
FRAME_REFERENCE = "base_link_reference"

#: foxglove.LogLevel
LOG_DEBUG, LOG_INFO, LOG_WARNING, LOG_ERROR = 1, 2, 3, 4

_NANOS = 1_000_000_000


def _time(description: str) -> dict:
    return {"type": "object", "title": "time", "description": description,
            "properties": {"sec": {"type": "integer", "minimum": 0},
                           "nsec": {"type": "integer", "minimum": 0, "maximum": _NANOS - 1}}}


def _components(title: str, description: str, names: str, unit: str) -> dict:
    return {"title": title, "description": description, "type": "object",
            "properties": {c: {"type": "number", "description": f"{c} {unit}"} for c in names},
            "required": list(names)}


FRAME_TRANSFORM_SCHEMA = {
    "title": "foxglove.FrameTransform",
    "description": "Pose of a child frame in its parent frame (Foxglove well-known schema)",
    "type": "object",
    "properties": {
        "timestamp": _time("time of the transform: the log time, wall clock"),
        "parent_frame_id": {"type": "string", "description": "parent frame"},
        "child_frame_id": {"type": "string", "description": "child frame"},
        "translation": _components("foxglove.Vector3", "[m] origin of the child frame in the parent frame",
                                   "xyz", "component"),
        "rotation": _components("foxglove.Quaternion", "[-] orientation of the child frame in the parent frame",
                                "xyzw", "value"),
    },
    "required": ["timestamp", "parent_frame_id", "child_frame_id", "translation", "rotation"],
}

LOG_SCHEMA = {
    "title": "foxglove.Log",
    "description": "A log message (Foxglove well-known schema)",
    "type": "object",
    "properties": {
        "timestamp": _time("time of the message: the log time, wall clock"),
        "level": {"title": "foxglove.LogLevel", "description": "log level",
                  "oneOf": [{"title": name, "const": k} for k, name in
                            enumerate(("UNKNOWN", "DEBUG", "INFO", "WARNING", "ERROR", "FATAL"))]},
        "message": {"type": "string", "description": "the message"},
        "name": {"type": "string", "description": "node name"},
        "file": {"type": "string", "description": "source file (empty: an event of the loop)"},
        "line": {"type": "integer", "minimum": 0, "description": "line in the file (0: none)"},
    },
    "required": ["timestamp", "level", "message", "name", "file", "line"],
}


def timestamp(ns: int) -> dict:
    """Foxglove's ``{sec, nsec}`` of a time in ns since the Unix epoch (≥ 0)."""
    sec, nsec = divmod(int(ns), _NANOS)
    return {"sec": sec, "nsec": nsec}


def frame_transform(ns: int, parent: str, child: str, translation, rotation) -> dict:
    """A ``foxglove.FrameTransform`` message."""
    x, y, z = (float(v) for v in translation)
    qx, qy, qz, qw = (float(v) for v in rotation)
    return {"timestamp": timestamp(ns), "parent_frame_id": parent, "child_frame_id": child,
            "translation": {"x": x, "y": y, "z": z}, "rotation": {"x": qx, "y": qy, "z": qz, "w": qw}}


def pose_transform(ns: int, child: str, eta) -> dict | None:
    """``ned → child`` of a pose η = (N, E, D, φ, θ, ψ); None if any of its values is not finite."""
    values = [float(v) for v in eta[:6]]
    if not all(math.isfinite(v) for v in values):
        return None
    w, x, y, z = quaternion_zyx(*values[3:])
    return frame_transform(ns, FRAME_NED, child, values[:3], (x, y, z, w))


_TRANSFORM_TEXT = ('{"timestamp":{"sec":%d,"nsec":%d},"parent_frame_id":%s,"child_frame_id":%s,'
                   '"translation":{"x":%r,"y":%r,"z":%r},"rotation":{"x":%r,"y":%r,"z":%r,"w":%r}}')


def pose_transform_json(ns: int, child: str, eta) -> str | None:
    """:func:`pose_transform` as compact JSON text, byte for byte what :func:`json.dumps` makes of
    it, without the dict (the flight recorder writes three a tick); None if a value is not finite."""
    values = list(map(float, eta[:6]))
    if len(values) != 6:  # not a pose: whatever pose_transform makes of it (it refuses it)
        msg = pose_transform(ns, child, eta)
        return None if msg is None else json.dumps(msg, separators=(",", ":"))
    if not all(map(math.isfinite, values)):
        return None
    w, x, y, z = quaternion_zyx(values[3], values[4], values[5])
    sec, nsec = divmod(int(ns), _NANOS)
    return _TRANSFORM_TEXT % (sec, nsec, _FRAME_TEXT[FRAME_NED], _frame_text(child),
                              values[0], values[1], values[2], x, y, z, w)


_FRAME_TEXT: dict[str, str] = {}


def _frame_text(frame: str) -> str:
    text = _FRAME_TEXT.get(frame)
    if text is None:
        text = _FRAME_TEXT[frame] = json.dumps(str(frame))
    return text


_frame_text(FRAME_NED)


def world_transform(ns: int) -> dict:
    """``world → ned``: a half turn about north (x), so that z is up in the display frame."""
    return frame_transform(ns, FRAME_WORLD, FRAME_NED, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))


def log_message(ns: int, level: int, message: str, name: str) -> dict:
    """A ``foxglove.Log`` message of the loop (no source file or line)."""
    return {"timestamp": timestamp(ns), "level": int(level), "message": str(message), "name": str(name),
            "file": "", "line": 0}
