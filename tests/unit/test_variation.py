"""A sweep's perturbation: a pure function of (seed, variation), nominal where a spread is zero."""

import argparse
import math
from dataclasses import replace

import numpy as np
import pytest

from firmware_sim.truth import SimConditions
from firmware_sim.variation import Variation, draw
from rov_hil.estimation.specs import SensorSpecs
from rov_hil_app.options import variation, vary, vary_spec


def test_no_variation_draws_the_nominal_run_exactly():
    p = draw(Variation(), 7)
    assert p.start.tolist() == [0.0] * 6 and all(math.copysign(1.0, x) > 0 for x in p.start)  # no −0.0
    assert p.noise_factor.tolist() == [1.0] * 4 and p.bias_factor.tolist() == [1.0] * 2 and p.faults == ()
    specs = SensorSpecs()
    assert p.sensor_specs(specs) is specs
    cond = SimConditions.load("paper")
    assert p.conditions(cond) is cond


def test_the_draw_is_a_pure_function_of_seed_and_variation():
    v = Variation(noise=0.3, bias=0.5, start_m=0.2, start_tilt_deg=3.0, start_yaw_deg=10.0, thrusters_dead=2)
    a, b = draw(v, 11), draw(v, 11)
    np.testing.assert_array_equal(a.start, b.start)
    np.testing.assert_array_equal(a.noise_factor, b.noise_factor)
    assert a.faults == b.faults
    c = draw(v, 12)
    assert not np.array_equal(a.start, c.start)


def test_each_spread_stays_within_its_bounds_and_leaves_the_others_alone():
    v = Variation(noise=0.2, bias=0.5, start_m=0.1, start_tilt_deg=2.0, start_yaw_deg=5.0, thrusters_dead=3,
                  dead_onset_s=(4.0, 6.0))
    for seed in range(50):
        p = draw(v, seed)
        assert np.all(np.abs(p.start[:3]) <= 0.1) and np.all(np.abs(p.start[3:5]) <= math.radians(2.0))
        assert abs(p.start[5]) <= math.radians(5.0)
        assert np.all(np.abs(p.noise_factor - 1) <= 0.2) and np.all(np.abs(p.bias_factor - 1) <= 0.5)
        targets = [f.target for f in p.faults]
        assert len(set(targets)) == 3 and all(0 <= t < 8 for t in targets)
        assert all(f.kind == "thruster_dead" and 4.0 <= f.onset_s <= 6.0 for f in p.faults)
    # widening the yaw spread moves the yaw only, by exactly the ratio of the spreads
    wide = draw(replace(v, start_yaw_deg=10.0), 3)
    base = draw(v, 3)
    np.testing.assert_array_equal(wide.start[:5], base.start[:5])
    assert wide.start[5] == pytest.approx(2 * base.start[5], rel=1e-15)
    np.testing.assert_array_equal(wide.noise_factor, base.noise_factor)
    assert wide.faults == base.faults


def test_conditions_and_sensor_levels_follow_the_variation():
    cond = SimConditions.load("paper")
    v = Variation(inertia=0.3, damping=0.1, disturbance=2.0, frequency_rad_s=(0.5, 0.6), noise=0.2)
    c = v.conditions(cond)
    assert (c.inertia_error, c.damping_error, c.mass_error, c.added_mass_error) == (0.3, 0.1, cond.mass_error,
                                                                                     cond.added_mass_error)
    np.testing.assert_array_equal(c.amplitude_max, 2 * cond.amplitude_max)
    np.testing.assert_array_equal(c.constant_max, 2 * cond.constant_max)
    assert c.frequency_range == (0.5, 0.6)
    p = draw(v, 5)
    s0 = SensorSpecs()
    s = p.sensor_specs(s0)
    assert s.arm.noise_rad == s0.arm.noise_rad * p.noise_factor[0]
    assert s.imu.gyro_noise_density == s0.imu.gyro_noise_density * p.noise_factor[1]
    assert s.depth.noise_m == s0.depth.noise_m * p.noise_factor[3]
    assert s.imu.gyro_bias_sigma == s0.imu.gyro_bias_sigma  # no bias spread asked for


def test_vary_text_round_trips_and_none_drops_the_defaults():
    v = variation([vary("inertia=0.3,start_m=0.1"), vary("frequency_rad_s=0.1:2,thrusters_dead=1,noise=0.25")])
    assert v == Variation(inertia=0.3, start_m=0.1, frequency_rad_s=(0.1, 2.0), thrusters_dead=1, noise=0.25)
    assert variation([vary(vary_spec(v))]) == v
    assert vary_spec(Variation()) == ""
    base = Variation(noise=0.2, start_m=0.1)
    assert variation([vary("start_m=0.3")], base) == Variation(noise=0.2, start_m=0.3)
    assert variation([vary("none,damping=0.1")], base) == Variation(damping=0.1)


@pytest.mark.parametrize("text, message", [
    ("inertia", "KEY=VALUE"), ("stiffness=0.2", "KEY=VALUE"), ("inertia=0.9", "≤ 0.5"), ("noise=-0.1", "≥ 0"),
    ("thrusters_dead=1.5", "integer"), ("frequency_rad_s=2:1", "LO must be ≤ HI"), ("frequency_rad_s=2", "LO:HI"),
    ("start_m=nan", "finite"),
])
def test_a_bad_vary_item_is_named(text, message):
    with pytest.raises(argparse.ArgumentTypeError, match=message):
        vary(text)
