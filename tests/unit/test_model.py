import math

import numpy as np
import pytest

from rov_hil.kinematics import jacobian, jacobian_dot, jacobian_inv
from rov_hil.model import VehicleModel, m2c, rigid_body_mass


def random_state(rng):
    eta = np.r_[rng.uniform(-3, 3, 3), rng.uniform(-0.8, 0.8), rng.uniform(-0.8, 0.8), rng.uniform(-3, 3)]
    nu = np.r_[rng.normal(0, 0.5, 3), rng.normal(0, 0.3, 3)]
    return eta, nu


def test_mass_matrix_symmetric_positive_definite(model):
    np.testing.assert_allclose(model.M, model.M.T, atol=1e-14)
    assert np.all(np.linalg.eigvalsh(model.M) > 0)


def test_rigid_body_mass_with_cg_offset_is_spd(vehicle):
    from dataclasses import replace
    p = replace(vehicle.params, r_g=np.array([0.02, -0.01, 0.03]))
    M = rigid_body_mass(p)
    np.testing.assert_allclose(M, M.T, atol=1e-14)
    assert np.all(np.linalg.eigvalsh(M) > 0)


def test_coriolis_from_m2c_is_skew_symmetric(model, rng):
    for _ in range(10):
        _, nu = random_state(rng)
        C = model.coriolis(nu)
        np.testing.assert_allclose(C, -C.T, atol=1e-12)
        # a skew C does no work: νᵀ C(ν) ν = 0
        assert nu @ C @ nu == pytest.approx(0.0, abs=1e-12)


def test_m2c_is_linear_in_mass(model, rng):
    _, nu = random_state(rng)
    np.testing.assert_allclose(m2c(model.M_rb, nu) + m2c(model.M_a, nu), m2c(model.M, nu), atol=1e-12)


def test_earth_frame_mass_spd(model, rng):
    for _ in range(10):
        eta, nu = random_state(rng)
        Me = model.earth_frame(eta, nu).M
        np.testing.assert_allclose(Me, Me.T, atol=1e-10)
        assert np.all(np.linalg.eigvalsh(Me) > 0)


def test_skew_symmetry_of_mdot_minus_2c(model, rng):
    """xᵀ(Ṁ_η − 2C_η)x = 0 for every x (Hoang & Kreuzer, used in eq. 14)."""
    for _ in range(10):
        eta, nu = random_state(rng)
        eta_dot = jacobian(eta) @ nu
        h = 1e-6
        Md = (model.earth_frame(eta + h * eta_dot, nu).M - model.earth_frame(eta - h * eta_dot, nu).M) / (2 * h)
        N = Md - 2 * model.earth_frame(eta, nu).C
        for x in rng.normal(size=(5, 6)):
            assert x @ N @ x == pytest.approx(0.0, abs=1e-6 * (1 + np.abs(N).max()))


def test_earth_frame_and_body_frame_give_same_wrench(model, rng):
    for _ in range(10):
        eta, nu = random_state(rng)
        nu_dot = rng.normal(size=6)
        J, Ji = jacobian(eta), jacobian_inv(eta)
        eta_dot = J @ nu
        eta_ddot = J @ nu_dot + jacobian_dot(eta, nu) @ nu
        ef = model.earth_frame(eta, nu)
        tau_earth = ef.M @ eta_ddot + ef.C @ eta_dot + ef.D @ eta_dot + ef.g
        tau_body = model.body_wrench(eta, nu, nu_dot)
        np.testing.assert_allclose(tau_earth, Ji.T @ tau_body, atol=1e-10)


def test_restoring_forces_closed_form(vehicle):
    from dataclasses import replace
    p = vehicle.params
    m = VehicleModel(p)
    g0 = m.restoring(np.zeros(6))
    assert g0[2] == pytest.approx(-(p.weight - p.buoyancy))  # g_z = −(W − B) cos θ cos φ
    assert g0[3] == pytest.approx(0.0) and g0[4] == pytest.approx(0.0)
    # rolled by φ: the metacentric moment −z_b B sin φ (r_b above the CO)
    phi = 0.2
    g = m.restoring(np.array([0, 0, 0, phi, 0, 0]))
    # K = (z_g W − z_b B) cos θ sin φ (Fossen 2021 eq. 4.6 with y_g = y_b = 0)
    assert g[3] == pytest.approx((p.r_g[2] * p.weight - p.r_b[2] * p.buoyancy) * math.sin(phi))
    assert g[3] > 0  # a restoring moment against the roll
    heavy = replace(p, volume=p.volume * 0.9)
    nu_dot = VehicleModel(heavy).acceleration(np.zeros(6), np.zeros(6), np.zeros(6))
    assert nu_dot[2] > 0  # a heavy vehicle sinks (NED +z is down)


def test_acceleration_inverts_body_wrench(model, rng):
    eta, nu = random_state(rng)
    nu_dot = rng.normal(size=6)
    tau = model.body_wrench(eta, nu, nu_dot)
    np.testing.assert_allclose(model.acceleration(eta, nu, tau), nu_dot, atol=1e-10)
