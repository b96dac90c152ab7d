"""The flight log's fast JSON (its health channel, Foxglove's transforms) is byte for byte what
json.dumps writes: a value the fast path cannot write is refused, never written as wrong text."""

import json
import math

import numpy as np

from rov_hil.runtime import foxglove_messages as fox
from rov_hil.runtime.log_json import encode, layout


def test_encode_refuses_what_it_cannot_write_and_takes_a_tail():
    lay = layout(("a", "b"), (1.0, np.zeros(2)))
    assert encode(lay, (0.1, np.array([1.5, -2.0])), ',"c":[]') == '{"a":0.1,"b":[1.5,-2.0],"c":[]}'
    assert json.loads(encode(lay, (0.1, np.array([1e-300, 1e300])))) == {"a": 0.1, "b": [1e-300, 1e300]}
    for bad in ((math.nan, np.zeros(2)), (1.0, np.zeros(3)), ("x", np.zeros(2)), (None, np.zeros(2)),
                (1.0, 2.0), (1.0, np.array(["a", "b"]))):
        assert encode(lay, bad) is None, bad
    assert layout(("a",), ("text",)) is None  # not a record of numbers: no layout


def test_pose_transform_text_is_the_dict_s_json(rng):
    for _ in range(200):
        eta = rng.standard_normal(6) * 10.0 ** rng.integers(-8, 4)
        ns = int(rng.integers(0, 2**62))
        assert fox.pose_transform_json(ns, fox.FRAME_TRUTH, eta) == json.dumps(
            fox.pose_transform(ns, fox.FRAME_TRUTH, eta), separators=(",", ":"))
    assert fox.pose_transform_json(5, fox.FRAME_ESTIMATE, [0.0, float("nan"), 0.0, 0.0, 0.0, 0.0]) is None
    assert fox.pose_transform_json(5, fox.FRAME_ESTIMATE, [0.0, 1.0, 0.0, 0.0, 0.0, math.inf]) is None
