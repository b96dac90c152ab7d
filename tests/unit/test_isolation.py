"""The reversed-thruster check (rov_hil.allocation.isolation) on synthetic data with a known answer.

A vehicle is driven by a sum of sines and a velocity feedback, allocated over its thrusters; its
true model is the nominal one off by up to 20 % (mass, added mass, damping), it has a constant and a
harmonic disturbance, and the check sees its body velocity with noise. One thruster's thrust is multiplied by
1 + δ; the check must flag a reversed one (δ = −2) and only it, read a dead one (δ = −1) as the most
negative without flagging it, and flag no thruster of a healthy vehicle.
"""

import numpy as np
import pytest

from rov_hil.allocation.effectiveness import effectiveness_matrix
from rov_hil.allocation.isolation import IsolationSettings, ThrusterIsolation, model_forces, solve_gains
from rov_hil.config import Section
from rov_hil.errors import ConfigError
from rov_hil.model import VehicleModel

DT = 0.005
KV = np.array([30.0, 30.0, 30.0, 3.0, 3.0, 3.0])  # [N·s/m, N·m·s/rad] velocity feedback
LAG = 0.05  # [s] the thrusters' lag, in the plant and in the check


NOISE = np.array([0.002, 0.002, 0.002, 0.01, 0.01, 0.01])  # [m/s, rad/s] 3× the EKF's error on ν


def drive(vehicle, factor, seed, duration=3.0, noise=NOISE):
    """Run the open-loop synthetic vehicle; returns the check and, per tick, its gains."""
    rng = np.random.default_rng(seed)
    th = vehicle.thrusters
    B = effectiveness_matrix(th.positions, th.axes)
    nominal = VehicleModel(vehicle.params)
    truth = VehicleModel(vehicle.params.scaled(mass=1.2, added_mass=0.8, linear_damping=1.2,
                                               quadratic_damping=0.8))
    iso = ThrusterIsolation(IsolationSettings(), nominal, B, LAG)
    pinv = np.linalg.pinv(B)
    amp = np.array([15.0, 15.0, 15.0, 1.5, 1.5, 1.5])
    freq = rng.uniform(2.0, 8.0, (3, 6))  # [rad/s] within the check's window of 0.5 s
    phase = rng.uniform(0, 2 * np.pi, (3, 6))
    d_const = rng.uniform(-5, 5, 6) * np.array([1, 1, 1, 0.1, 0.1, 0.1])
    eta, nu, thrust = np.zeros(6), np.zeros(6), np.zeros(th.count)
    found, gains = [], []
    healthy = np.ones(th.count, dtype=bool)
    for k in range(int(duration / DT)):
        t = k * DT
        tau = amp * np.sin(freq * t + phase).sum(axis=0) / 3 - KV * nu  # the velocity feedback keeps it near rest
        u = pinv @ tau  # the command [N]
        thrust += (1 - np.exp(-DT / LAG)) * (u * factor - thrust)  # the thrust the vehicle gets
        d = d_const + 0.3 * d_const * np.sin(0.2 * t)
        nu_dot = truth.acceleration(eta, nu, B @ thrust - d)
        nu = nu + DT * nu_dot
        eta = eta + DT * nu  # small angles: η̇ ≈ ν is enough for the check's data
        k_found = iso.update(DT, eta, nu + rng.normal(0, noise, 6), u, healthy)
        if k_found is not None:
            found.append((t, k_found))
            healthy[k_found] = False
        gains.append(iso.state.gains.copy())
    return found, np.array(gains)


@pytest.mark.parametrize("bad", [1, 6])
def test_a_reversed_thruster_is_found_and_its_gain_is_minus_two(vehicle, bad):
    factor = np.ones(8)
    factor[bad] = -1.0
    found, gains = drive(vehicle, factor, seed=bad)
    assert [k for _, k in found] == [bad]
    assert found[0][0] < 1.0  # [s]
    at = gains[int(round(found[0][0] / DT))]
    assert np.all(np.delete(at, bad) > -0.75)  # the others read healthy when it is found
    mean = gains[int(0.5 / DT):].mean(axis=0)
    assert mean[bad] < -1.0 and np.all(np.delete(mean, bad) > -0.5)


def test_a_dead_thruster_reads_negative_and_is_not_called_reversed(vehicle):
    factor = np.ones(8)
    factor[3] = 0.0
    found, gains = drive(vehicle, factor, seed=3)
    assert found == []
    mean = gains[int(0.5 / DT):].mean(axis=0)
    assert np.argmin(mean) == 3 and mean[3] < -0.5
    assert gains[:, 3].min() > -1.5


@pytest.mark.parametrize("seed", [0, 1])
def test_a_healthy_noisy_vehicle_is_never_flagged(vehicle, seed):
    found, gains = drive(vehicle, np.ones(8), seed=seed, noise=2 * NOISE)
    assert found == []
    assert gains.min() > -1.0  # a third of the way from the threshold (−1.5) to 0


def test_model_forces_equal_the_matrix_route(vehicle, rng):
    model = VehicleModel(vehicle.params)
    iso = ThrusterIsolation(IsolationSettings(), model, np.eye(6, 8))
    for _ in range(20):
        eta, nu = rng.normal(0, 0.3, 6), rng.normal(0, 0.5, 6)
        np.testing.assert_allclose(model_forces(iso.nom, eta, nu), model.body_wrench(eta, nu, np.zeros(6)),
                                   rtol=0, atol=1e-12)


def test_the_closed_form_equals_a_least_squares_fit_with_the_disturbance(rng):
    """eq. R3 (w eliminated) against the 14-unknown least squares it replaces, one window, λ = 1."""
    B = rng.normal(size=(6, 8))
    W = np.array([1, 1, 1, 4, 4, 4.0])
    G, BtW = (B.T * W) @ B, B.T * W
    delta, w = rng.normal(size=8), rng.normal(size=6)
    U = rng.normal(size=(300, 8))
    R = np.array([B @ (delta * u) + w for u in U]) + rng.normal(0, 0.01, (300, 6))
    s, ubar, rbar = 300.0, U.sum(axis=0), R.sum(axis=0)
    P = U.T @ U
    q = sum(u * (BtW @ r) for u, r in zip(U, R))
    closed = solve_gains(G, s, ubar, rbar, P, q, BtW, prior=0.0)
    Phi = np.vstack([np.hstack([B * u, np.eye(6)]) for u in U]) * np.sqrt(np.tile(W, 300))[:, None]
    full = np.linalg.lstsq(Phi, R.ravel() * np.sqrt(np.tile(W, 300)), rcond=None)[0]
    np.testing.assert_allclose(closed, full[:8], rtol=0, atol=1e-9)
    np.testing.assert_allclose(closed, delta, atol=0.05)


def test_settings_are_checked():
    assert IsolationSettings.from_section(Section({}, "control.isolation", "v.toml")) == IsolationSettings()
    with pytest.raises(ConfigError, match=r"control.isolation.reversed_below: -0.5 must be ≤ -1.0"):
        IsolationSettings.from_section(Section({"reversed_below": -0.5}, "control.isolation", "v.toml"))
    with pytest.raises(ConfigError, match=r"window_s: 0.0 must be > 0.0"):
        IsolationSettings.from_section(Section({"window_s": 0.0}, "control.isolation", "v.toml"))
    with pytest.raises(ConfigError, match=r"unknown key 'windw_s' \(did you mean 'window_s'\?\)"):
        IsolationSettings.from_section(Section({"windw_s": 1.0}, "control.isolation", "v.toml"))
