"""The flight log's fast JSON is byte for byte the reference encoding (clean + json.dumps), whatever
the values: a value the fast path cannot write goes through the reference, never wrong text."""

import dataclasses
import enum
import json
import math

import numpy as np
import pytest

from rov_hil.contract.messages import ControlStatus, Estimate, SimTruth, ThrusterCommand
from rov_hil.control.reference import ReferenceSample
from rov_hil.runtime import foxglove_messages as fox
from rov_hil.runtime.log_json import dumps, encode, layout, tick_record
from rov_hil.runtime.loop_stats import LoopSample


def reference(t, obj) -> str:
    return dumps({"t_tick": t, **dataclasses.asdict(obj)})


class Mode(enum.IntEnum):
    HOLD = 3


def records(rng):
    """Payloads as the loop makes them: full-precision floats, zeros, ints, tiny and huge values."""
    for k in range(50):
        t = k / 200.0
        v = rng.standard_normal(24) * 10.0 ** rng.integers(-20, 20, 24)
        yield t, Estimate(seq=k, t_sample=t, t_publish=t + 1e-4, eta=v[:6], nu=v[6:12], sigma_eta=np.abs(v[12:18]),
                          health=k % 3, sensor_flags=k % 8, sensor_age=np.zeros(3))
        yield t, ControlStatus(seq=k, t_sample=t, t_publish=t, mode=3, armed=1, rho=v[:3], s_norm=float(v[3]),
                               tau=v[4:10], unallocated=np.zeros(6), period=0.005, compute=1e-4 * k,
                               overruns=k, ticks=k + 1, failsafe=0)
        yield t, ThrusterCommand(seq=k, t_sample=t, t_publish=t, armed=1, normalized=v[:8], force=-v[8:16])
        yield t, SimTruth(seq=k, t_sample=t, t_publish=t, eta=v[:6], nu=v[6:12], thrust=v[12:20])
        yield t, ReferenceSample(v[:6], v[6:12], v[12:18])
        yield t, LoopSample(k, t, float("nan") if k == 0 else 0.005, 0.0, float(v[0]), 0, k + 1)


def test_tick_records_are_the_reference_text_byte_for_byte(rng):
    for t, obj in records(rng):
        assert tick_record(t, obj) == reference(t, obj), type(obj).__name__


@pytest.mark.parametrize("odd", [
    {"s_norm": float("nan")}, {"s_norm": float("inf")}, {"rho": np.array([1.0, -np.inf, 0.0])},
    {"s_norm": np.float64(0.25)}, {"mode": np.int64(2)}, {"armed": True}, {"mode": Mode.HOLD},
    {"tau": np.arange(6)}, {"tau": np.array([True] * 6)}, {"tau": np.zeros(5)}, {"tau": np.zeros((2, 3))},
    {"tau": [0.5] * 6}, {"tau": np.float32([0.1] * 6)}, {"s_norm": 10**30}, {"s_norm": 1e308},
])
def test_values_off_the_fast_path_are_written_as_the_reference_writes_them(odd):
    # the layout is built from a plain record first, as the recorder meets them
    plain = ControlStatus(seq=1, t_sample=0.5, t_publish=0.5, rho=np.ones(3), tau=np.ones(6))
    assert tick_record(0.5, plain) == reference(0.5, plain)
    status = dataclasses.replace(plain, **odd)
    assert tick_record(0.5, status) == reference(0.5, status)
    assert tick_record(None, status) == reference(None, status)  # a tick time that was not finite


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
