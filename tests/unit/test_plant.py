from dataclasses import replace

import numpy as np
import pytest

from firmware_sim.disturbance import HarmonicDisturbance
from firmware_sim.integrate import rk4_step
from firmware_sim.plant import TruthPlant
from firmware_sim.thrusters import ThrusterBank
from firmware_sim.truth import SimConditions, truth_params
from rov_hil.model import VehicleModel


def test_plant_rhs_matches_the_model(vehicle, rng):
    """The simulator's hand-written right-hand side against rov_hil.model (two routes, one answer)."""
    for r_g in ([0, 0, 0], [0.01, -0.02, 0.03]):  # diagonal fast path and the general path
        p = replace(vehicle.params, r_g=np.array(r_g, dtype=float))
        d = HarmonicDisturbance.random(rng, [2] * 6, [1] * 6, (0.2, 1.0))
        plant = TruthPlant(p, d)
        model = VehicleModel(p)
        for _ in range(10):
            x = np.r_[rng.uniform(-2, 2, 3), rng.uniform(-0.7, 0.7, 3), rng.normal(0, 0.5, 6)]
            tau = rng.normal(0, 10, 6)
            t = rng.uniform(0, 10)
            xd = plant.derivative(t, x, tau)
            ref_nu_dot = model.acceleration(x[:6], x[6:], tau - d(t))
            from rov_hil.kinematics import jacobian
            np.testing.assert_allclose(xd[:6], jacobian(x[:6]) @ x[6:], atol=1e-12)
            np.testing.assert_allclose(xd[6:], ref_nu_dot, atol=1e-10)


def test_plant_step_equals_generic_rk4(vehicle, rng):
    plant = TruthPlant(vehicle.params, HarmonicDisturbance.random(rng, [2] * 6, [1] * 6, (0.2, 1.0)))
    plant.x = np.r_[0.1, 0.2, 0.3, 0.1, -0.1, 0.5, rng.normal(0, 0.3, 6)]
    tau = rng.normal(0, 5, 6)
    expected = rk4_step(lambda t, x: plant.derivative(t, x, tau), plant.t, plant.x.copy(), 0.005)
    plant.step(0.005, tau)
    np.testing.assert_allclose(plant.x, expected, atol=1e-14)


def test_rk4_is_fourth_order():
    # ẋ = −x, exact e^{−t}: halving h divides the error by ~16
    f = lambda t, x: -x
    errs = []
    for h in (0.1, 0.05):
        x = np.array([1.0])
        for _ in range(int(round(1 / h))):
            x = rk4_step(f, 0.0, x, h)
        errs.append(abs(x[0] - np.exp(-1.0)))
    assert 14 < errs[0] / errs[1] < 18


def test_kinetic_energy_conserved_without_damping_thrust_or_restoring(vehicle):
    p = replace(vehicle.params, linear_damping=np.zeros(6), quadratic_damping=np.zeros(6),
                volume=vehicle.params.mass / vehicle.params.rho, r_b=np.zeros(3), r_g=np.zeros(3))
    plant = TruthPlant(p, nu0=np.array([0.4, -0.2, 0.1, 0.3, -0.2, 0.5]))
    e0 = plant.kinetic_energy()
    for _ in range(2000):  # 10 s at 200 Hz
        plant.step(0.005, np.zeros(6))
    assert plant.kinetic_energy() == pytest.approx(e0, rel=1e-6)
    # and the motion was not trivial: the velocities changed (Coriolis coupling)
    assert np.linalg.norm(plant.nu - np.array([0.4, -0.2, 0.1, 0.3, -0.2, 0.5])) > 0.05


def test_damping_dissipates_energy(vehicle):
    p = replace(vehicle.params, volume=vehicle.params.mass / vehicle.params.rho, r_b=np.zeros(3))
    plant = TruthPlant(p, nu0=np.array([0.4, -0.2, 0.1, 0.3, -0.2, 0.5]))
    e = [plant.kinetic_energy()]
    for _ in range(400):
        plant.step(0.005, np.zeros(6))
        e.append(plant.kinetic_energy())
    assert np.all(np.diff(e) <= 1e-12)
    assert e[-1] < 0.5 * e[0]


def test_truth_parameters_within_configured_errors(vehicle):
    cond = SimConditions.load("paper")
    for seed in range(10):
        tp = truth_params(vehicle.params, cond, np.random.default_rng(seed))
        ratio = np.asarray(tp.added_mass) / np.asarray(vehicle.params.added_mass)
        assert np.all(np.abs(ratio - 1) <= cond.added_mass_error + 1e-12)
        assert np.all(np.abs(np.asarray(tp.quadratic_damping) / vehicle.params.quadratic_damping - 1) <= 0.2 + 1e-12)
        assert tp.buoyancy > tp.weight  # slightly positively buoyant
        assert tp.buoyancy / tp.weight == pytest.approx(1 + cond.buoyancy_excess)
        assert np.all(np.linalg.eigvalsh(tp.inertia) > 0)


def test_thruster_lag_and_dead_band(vehicle):
    bank = ThrusterBank(vehicle.thrusters.thrust_map, 0.05, 8)
    bank.set_command(np.full(8, 0.5))
    target = bank.static_force()
    f = bank.advance(0.05)
    np.testing.assert_allclose(f, target * (1 - np.exp(-1)), rtol=1e-12)
    bank.set_command(np.full(8, 0.05))  # 1520 µs: inside the 1472-1528 dead band
    assert np.all(bank.static_force() == 0.0)
    bank.set_command(np.array([np.nan, np.inf, 2.0, -2.0, 0, 0, 0, 0]))
    assert bank.command[0] == 0.0 and bank.command[1] == 0.0  # non-finite → neutral, never a spike
    assert bank.command[2] == 1.0 and bank.command[3] == -1.0
