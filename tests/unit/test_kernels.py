"""The compiled kernels (:mod:`rov_hil.jit`) against the readable versions they stand for.

Each test builds the same component twice, once with the compiled kernels switched off (the
readable code, the oracle), and feeds both the same random inputs: they agree to 1e-12. Without
numba both are the readable version, and the tests still hold (trivially) — the fallback runs.
"""

from contextlib import contextmanager
from dataclasses import replace

import numpy as np
import pytest

from firmware_sim.disturbance import HarmonicDisturbance
from firmware_sim.plant import TruthPlant
from rov_hil import jit


@contextmanager
def readable():
    """Build with the readable versions inside the block."""
    old = jit.set_enabled(False)
    try:
        yield
    finally:
        jit.set_enabled(old)


def test_kernels_are_in_use_where_numba_imports():
    pytest.importorskip("numba")
    assert jit.kernels("firmware_sim.plant_kernels") is not None
    with readable():
        assert jit.kernels("firmware_sim.plant_kernels") is None


def test_a_missing_kernel_module_falls_back_with_a_note(caplog):
    with caplog.at_level("WARNING", logger="rov_hil.jit"):
        assert jit.kernels("firmware_sim.no_such_kernels") is None
    assert "readable Python version runs instead" in caplog.text


@pytest.mark.parametrize("r_g", ([0, 0, 0], [0.01, -0.02, 0.03]))  # diagonal M and the general path
def test_plant_step_compiled_equals_readable(vehicle, rng, r_g):
    p = replace(vehicle.params, r_g=np.array(r_g, dtype=float))
    d = HarmonicDisturbance.random(rng, [2] * 6, [1] * 6, (0.2, 1.0))
    x0 = np.r_[rng.uniform(-2, 2, 3), rng.uniform(-0.7, 0.7, 3), rng.normal(0, 0.5, 6)]
    fast = TruthPlant(p, d, eta0=x0[:6], nu0=x0[6:])
    with readable():
        slow = TruthPlant(p, d, eta0=x0[:6], nu0=x0[6:])
    assert slow._kernel is None
    for _ in range(200):
        tau = rng.normal(0, 20, 6)
        h = rng.uniform(0.001, 0.01)
        fast.step(h, tau)
        slow.step(h, tau)
        np.testing.assert_allclose(fast.x, slow.x, rtol=0, atol=1e-12)
        np.testing.assert_allclose(fast.nu_dot, slow.nu_dot, rtol=0, atol=1e-12)
    assert fast.t == slow.t
