"""Foxglove's well-known messages: the quaternion of R_b^n against the rotation matrix, the time split,
the field names against foxglove-sdk's own message classes."""

import math

import numpy as np
import pytest

from rov_hil.kinematics import rotation_zyx
from rov_hil.runtime import foxglove_messages as fox


def rotation_of(q) -> np.ndarray:
    """Rotation matrix of a unit quaternion (x, y, z, w)."""
    x, y, z, w = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def test_pose_rotation_is_body_to_ned_in_foxglove_order(rng):
    for phi, theta, psi in rng.uniform([-math.pi, -1.5, -math.pi], [math.pi, 1.5, math.pi], (200, 3)):
        tf = fox.pose_transform(0, "base_link", [0.0, 0.0, 0.0, phi, theta, psi])
        q = [tf["rotation"][c] for c in "xyzw"]
        assert math.isclose(math.fsum(c * c for c in q), 1.0, abs_tol=1e-14)
        assert np.allclose(rotation_of(q), rotation_zyx(phi, theta, psi), atol=1e-12, rtol=0)


def test_world_frame_is_ned_turned_z_up():
    tf = fox.world_transform(0)
    r = rotation_of([tf["rotation"][c] for c in "xyzw"])
    assert (tf["parent_frame_id"], tf["child_frame_id"]) == ("world", "ned")
    assert np.array_equal(r @ [1.0, 0.0, 0.0], [1.0, 0.0, 0.0])  # north stays x
    assert np.allclose(r @ [0.0, 0.0, 1.0], [0.0, 0.0, -1.0])  # down is −z of the display frame


def test_pose_transform_and_time():
    assert fox.timestamp(1_765_000_000_999_999_999) == {"sec": 1_765_000_000, "nsec": 999_999_999}
    tf = fox.pose_transform(5, "base_link", [1.0, -2.0, 3.0, 0.0, 0.0, math.pi / 2])
    assert tf["translation"] == {"x": 1.0, "y": -2.0, "z": 3.0} and tf["parent_frame_id"] == "ned"
    assert tf["rotation"]["z"] == pytest.approx(math.sqrt(0.5)) and tf["timestamp"] == {"sec": 0, "nsec": 5}
    assert fox.pose_transform(5, "base_link", [0.0, float("nan"), 0.0, 0.0, 0.0, 0.0]) is None


def test_messages_have_foxglove_fields():
    """Every required field of the schema is in the message, and foxglove-sdk's classes take them."""
    tf = fox.pose_transform(1_765_000_000_000_000_001, "base_link", [1.0, 2.0, 3.0, 0.1, 0.2, 0.3])
    log = fox.log_message(1_765_000_000_000_000_001, fox.LOG_INFO, "armed", "control")
    assert set(fox.FRAME_TRANSFORM_SCHEMA["required"]) == set(tf)
    assert set(fox.LOG_SCHEMA["required"]) == set(log)
    sdk = pytest.importorskip("foxglove.messages")
    stamp = sdk.Timestamp(**tf["timestamp"])
    sdk.FrameTransform(timestamp=stamp, parent_frame_id=tf["parent_frame_id"], child_frame_id=tf["child_frame_id"],
                       translation=sdk.Vector3(**tf["translation"]), rotation=sdk.Quaternion(**tf["rotation"]))
    assert sdk.Log(timestamp=stamp, level=sdk.LogLevel.Info, message=log["message"], name=log["name"],
                   file=log["file"], line=log["line"]).encode()
    assert int(sdk.LogLevel.Info.value) == log["level"]
    assert sdk.FrameTransform.get_schema().name == fox.FRAME_TRANSFORM_SCHEMA["title"]
    assert sdk.Log.get_schema().name == fox.LOG_SCHEMA["title"]
