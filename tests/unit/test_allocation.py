import numpy as np
import pytest

from rov_hil.allocation.allocator import Allocator
from rov_hil.allocation.effectiveness import effectiveness_matrix
from rov_hil.allocation.thruster_map import (
    int14_to_normalized, load_thruster_table, normalized_to_int14, normalized_to_pwm, pwm_to_normalized,
)
from rov_hil.errors import ConfigError


@pytest.fixture
def alloc(vehicle):
    th = vehicle.thrusters
    B = effectiveness_matrix(th.positions, th.axes)
    return Allocator(B, th.f_min, th.f_max, vehicle.allocation_weights, vehicle.priority_groups)


def test_effectiveness_matrix_columns(vehicle):
    th = vehicle.thrusters
    B = effectiveness_matrix(th.positions, th.axes)
    assert B.shape == (6, 8)
    assert np.linalg.matrix_rank(B) == 6
    i = 0
    np.testing.assert_allclose(B[:3, i], th.axes[i])
    np.testing.assert_allclose(B[3:, i], np.cross(th.positions[i], th.axes[i]))


def test_feasible_wrench_is_produced_exactly(alloc, rng):
    for _ in range(50):
        tau = rng.uniform(-1, 1, 6) * np.array([20, 20, 20, 2, 2, 2])
        r = alloc.allocate(tau)
        if not r.saturated:
            np.testing.assert_allclose(alloc.B @ r.u, tau, atol=1e-10)
            np.testing.assert_allclose(r.unallocated, 0, atol=1e-10)


def test_pseudo_inverse_is_minimum_norm(alloc, rng):
    tau = np.array([10.0, -5, 8, 0.5, -0.3, 1.0])
    u = alloc.allocate(tau).u
    N = np.linalg.svd(alloc.B)[2][6:].T  # null space of B
    for z in rng.normal(size=(10, 2)):
        assert np.linalg.norm(u) <= np.linalg.norm(u + N @ z) + 1e-12


def test_saturation_keeps_wrench_direction_within_each_group(alloc, vehicle, rng):
    for _ in range(50):
        tau = rng.uniform(-1, 1, 6) * np.array([400, 400, 400, 40, 40, 40])
        r = alloc.allocate(tau)
        assert np.all(r.u <= vehicle.thrusters.f_max + 1e-9) and np.all(r.u >= vehicle.thrusters.f_min - 1e-9)
        for g, a in zip(vehicle.priority_groups, r.scale):
            g = list(g)
            np.testing.assert_allclose(r.tau_achieved[g], a * tau[g], atol=1e-8)
        assert r.saturated


def test_clipping_would_bend_the_wrench(alloc, vehicle):
    """The reason for group scaling: per-thruster clipping changes the direction."""
    tau = np.array([300.0, 150.0, 0, 0, 0, 0.0])  # a horizontal demand far beyond the thrusters
    u_clip = np.clip(alloc.pinv @ tau, vehicle.thrusters.f_min, vehicle.thrusters.f_max)
    t_clip = alloc.B @ u_clip

    def cos(a, b):
        return a @ b / (np.linalg.norm(a) * np.linalg.norm(b))

    r = alloc.allocate(tau)
    assert cos(r.tau_achieved, tau) == pytest.approx(1.0, abs=1e-12)
    assert cos(t_clip, tau) < 1.0 - 1e-3


def test_failed_thruster_reallocation_still_produces_wrench(alloc):
    tau = np.array([15.0, -10.0, 12.0, 0.5, -0.4, 1.2])
    for failed in range(8):
        mask = np.ones(8, dtype=bool)
        mask[failed] = False
        assert alloc.set_healthy(mask)
        r = alloc.allocate(tau)
        assert r.u[failed] == 0.0
        np.testing.assert_allclose(alloc.B @ r.u, tau, atol=1e-9)
    assert not alloc.set_healthy(mask)  # same mask: no re-solve


def test_rank_deficient_mask_is_refused_and_old_mask_kept(alloc):
    mask = np.ones(8, dtype=bool)
    mask[4:] = False  # no vertical thrusters: Z, K, M lost
    with pytest.raises(ConfigError, match="rank"):
        alloc.set_healthy(mask)
    assert alloc.healthy.all()


def test_non_finite_wrench_raises(alloc):
    with pytest.raises(ValueError, match="finite"):
        alloc.allocate(np.array([np.nan, 0, 0, 0, 0, 0]))


def test_t200_map_values_and_dead_band():
    m = load_thruster_table()
    assert m.max_forward == pytest.approx(51.4, abs=0.1)
    assert m.max_reverse == pytest.approx(-39.9, abs=0.1)
    assert m.dead_band_us == (1472.0, 1528.0)
    assert m.pwm_to_force(1500) == 0.0 and m.pwm_to_force(1480) == 0.0
    assert m.pwm_to_force(1700) == pytest.approx(17.9, abs=0.5)
    f = np.linspace(-39, 51, 91)
    np.testing.assert_allclose(m.pwm_to_force(m.force_to_pwm(f)), f, atol=1e-9)
    assert m.force_to_pwm(0.0) == 1500.0
    assert m.force_to_pwm(0.01) >= 1528.0 and m.force_to_pwm(-0.01) <= 1472.0  # dead-band compensation


def test_encodings():
    x = np.array([-1.0, -0.5, 0.0, 0.25, 1.0, 1.5])
    np.testing.assert_allclose(normalized_to_pwm(x), [1100, 1300, 1500, 1600, 1900, 1900])
    np.testing.assert_allclose(pwm_to_normalized([1100, 1500, 1900, 2500]), [-1, 0, 1, 1])
    np.testing.assert_array_equal(normalized_to_int14(x), [-8191, -4096, 0, 2048, 8191, 8191])
    np.testing.assert_allclose(int14_to_normalized([-8191, 0, 8191, 9000]), [-1, 0, 1, 1])
    q = np.linspace(-1, 1, 1001)
    assert np.max(np.abs(int14_to_normalized(normalized_to_int14(q)) - q)) <= 0.5 / 8191 + 1e-15


def test_clip_unit_equals_np_clip():
    from rov_hil.allocation.thruster_map import clip_unit

    x = np.array([-np.inf, -3.0, -1.0, -0.5, -0.0, 0.0, 0.25, 1.0, 7.0, np.inf, np.nan])
    np.testing.assert_array_equal(clip_unit(x), np.clip(x, -1.0, 1.0))
    assert clip_unit(2.5) == np.clip(2.5, -1.0, 1.0)
