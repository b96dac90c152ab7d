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
    from firmware_sim.plant import _load_kernels

    assert jit.kernels(_load_kernels) is not None
    with readable():
        assert jit.kernels(_load_kernels) is None


def _missing_kernels():
    from firmware_sim import no_such_kernels  # type: ignore[attr-defined]  # noqa: PLC0415

    return no_such_kernels


def test_a_missing_kernel_module_falls_back_with_a_note(caplog):
    with caplog.at_level("DEBUG", logger="rov_hil.jit"):
        assert jit.kernels(_missing_kernels) is None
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


def test_arm_ik_compiled_equals_readable(vehicle, rng):
    from rov_hil.arm import ArmGeometry

    fast = ArmGeometry.from_config(vehicle)
    with readable():
        slow = ArmGeometry.from_config(vehicle)
    assert slow._ik is None
    solved = 0
    for _ in range(200):
        q_true = rng.uniform(-1.2, 1.2, 6)
        try:
            eta = slow.forward(q_true)
        except Exception:
            continue
        q0 = q_true + rng.normal(0, 0.05, 6)  # a warm start off by a few degrees
        try:
            q_s, n_s = slow.solve_counted(eta, q0)
        except Exception as exc:  # outside the workspace: the same refusal
            with pytest.raises(type(exc)):
                fast.solve_counted(eta, q0)
            continue
        q_f, n_f = fast.solve_counted(eta, q0)
        assert n_f == n_s
        np.testing.assert_allclose(q_f, q_s, rtol=0, atol=1e-12)
        solved += 1
    assert solved > 150


def test_arm_ik_rotation_log_near_pi_compiled_equals_readable(vehicle):
    """The logarithm's branch near α = π (a start half a turn away in yaw)."""
    from rov_hil.arm import ArmGeometry

    fast = ArmGeometry.from_config(vehicle)
    with readable():
        slow = ArmGeometry.from_config(vehicle)
    eta = np.array([0.5, 0.3, 0.2, 0.0, 0.0, np.pi - 1e-4])
    q_s, n_s = slow.solve_counted(eta, np.zeros(6))
    q_f, n_f = fast.solve_counted(eta, np.zeros(6))
    assert n_f == n_s
    np.testing.assert_allclose(q_f, q_s, rtol=0, atol=1e-12)


def _random_state(rng):
    x = np.r_[rng.uniform(-3, 3, 3), rng.uniform(-0.5, 0.5, 2), rng.uniform(-7, 7), rng.normal(0, 0.5, 3),
              rng.normal(0, 0.01, 3), rng.normal(0, 0.05, 3)]
    A = rng.normal(0, 0.1, (15, 15))
    return x, A @ A.T + 1e-4 * np.eye(15)


def test_ekf_predict_and_pose_update_compiled_equal_readable(rng):
    from rov_hil.estimation.backends import EkfCore
    from rov_hil.estimation.measurements import Measurement
    from rov_hil.estimation.process import ProcessNoise

    noise = ProcessNoise(1.7e-4, 6e-4, 1e-5, 1e-4)
    coast = ProcessNoise(1e-2, 0.5, 1e-5, 1e-4)
    fast = EkfCore(noise, 9.81)
    with readable():
        slow = EkfCore(noise, 9.81)
    assert slow._kernels is None
    fused = rejected = 0
    for _ in range(200):
        x, P = _random_state(rng)
        fast.set_state(x, P)
        slow.set_state(x, P)
        gyro, accel = rng.normal(0, 0.2, 3), rng.normal(0, 0.5, 3) + [0, 0, -9.81]
        dt = rng.uniform(0.001, 0.01)
        n = coast if rng.uniform() < 0.2 else None
        fast.predict(gyro, accel, dt, n)
        slow.predict(gyro, accel, dt, n)
        np.testing.assert_allclose(fast.x, slow.x, rtol=0, atol=1e-12)
        np.testing.assert_allclose(fast.P, slow.P, rtol=0, atol=1e-12)
        B = rng.normal(0, 0.01, (6, 6))
        z = fast.x[:6] + rng.normal(0, 0.3, 6)
        meas = Measurement(z, B @ B.T + 1e-6 * np.eye(6), "arm", 0.0)
        gate = 10.0 ** rng.uniform(-2, 1)
        ok_f, d2_f = fast.update_pose(meas, gate)
        ok_s, d2_s = slow.update_pose(meas, gate)
        assert ok_f == ok_s
        assert d2_f == pytest.approx(d2_s, rel=1e-12)
        np.testing.assert_allclose(fast.x, slow.x, rtol=0, atol=1e-12)
        np.testing.assert_allclose(fast.P, slow.P, rtol=0, atol=1e-12)
        fused += ok_f
        rejected += not ok_f
    assert fused > 20 and rejected > 20  # both branches of the gate were taken


def test_ekf_predict_refuses_the_singularity_alike():
    from rov_hil.errors import SingularityError
    from rov_hil.estimation.backends import EkfCore
    from rov_hil.estimation.process import ProcessNoise

    noise = ProcessNoise(1.7e-4, 6e-4, 1e-5, 1e-4)
    fast = EkfCore(noise, 9.81)
    with readable():
        slow = EkfCore(noise, 9.81)
    x = np.zeros(15)
    x[4] = np.pi / 2
    for core in (fast, slow):
        core.set_state(x, np.eye(15))
        with pytest.raises(SingularityError, match="Euler-angle singularity"):
            core.predict(np.zeros(3), np.zeros(3), 0.005)
        np.testing.assert_array_equal(core.x, x)


def test_imu_buffer_on_arrays_equals_readable(rng):
    """Means over random intervals (before, between, past the samples; empty ones) alike while
    samples arrive in order, out of order, repeated, and the buffer is pruned."""
    pytest.importorskip("numba")
    from rov_hil.estimation import filter_kernels
    from rov_hil.estimation.filter import ImuArrayBuffer, ImuBuffer

    fast, slow = ImuArrayBuffer(filter_kernels, capacity=8), ImuBuffer()  # small: it grows
    t = 0.0
    for k in range(600):
        t += rng.uniform(0.001, 0.01)
        ts = t - rng.uniform(0.0, 0.03) if k % 7 == 3 else t  # now and then one out of order
        if k % 11 == 5:
            ts = slow.t[len(slow.t) // 2]  # a repeated time stamp: the first is kept
        v = tuple(rng.normal(0, 1, 6).tolist())
        fast.add(ts, v)
        slow.add(ts, v)
        if k % 5 == 0:
            fast.prune(t - 0.1)
            slow.prune(t - 0.1)
        assert fast.n == len(slow.t) and fast.latest == slow.latest and fast.newest == slow.newest
        for _ in range(3):
            a = t + rng.uniform(-0.4, 0.02)
            b = a + rng.choice([0.0, rng.uniform(0.0, 0.05)])
            np.testing.assert_allclose(fast.mean(a, b), slow.mean(a, b), rtol=0, atol=1e-12)
    assert len(fast.T) > 8  # it grew
    fast.clear()
    slow.clear()
    np.testing.assert_allclose(fast.mean(1.0, 2.0), slow.mean(1.0, 2.0), rtol=0, atol=0)


def test_estimator_output_compiled_equals_readable(vehicle, rng):
    """The estimate at the step time (output predictor from the horizon, σ, wrap, health) alike,
    before, inside and past the IMU samples, at the Euler-angle singularity and with a broken P."""
    from rov_hil.estimation import make_estimator
    from rov_hil.estimation.health import HEALTH_BAD

    fast = make_estimator(vehicle, "ekf")
    with readable():
        slow = make_estimator(vehicle, "ekf")
    assert slow._kernels is None
    bad = 0
    for i in range(300):
        x, P = _random_state(rng)
        if i % 10 == 3:
            x[4] = np.pi / 2 * rng.choice([-1.0, 1.0])  # ẋ refused: the estimate is bad
        if i % 20 == 7:
            P[3, 3] = np.nan  # a broken covariance: bad, σ unknown
        t_f = 10.0
        samples = [(t_f + rng.uniform(-0.02, 0.02), tuple(rng.normal(0, 0.3, 6).tolist())) for _ in range(8)]
        t = t_f + rng.uniform(-0.005, 0.03)
        states = []
        for est in (fast, slow):
            est.reset(x[:6], x[6:12], t_f)
            est.core.set_state(x, P)
            for ts, v in samples:
                est._imu.add(ts, v)
            states.append(est._output(t))
        a, b = states
        assert (a.health, a.sensor_flags, a.t) == (b.health, b.sensor_flags, b.t)
        bad += a.health == HEALTH_BAD
        for f in ("eta", "nu", "sigma_eta", "sigma_nu", "sensor_age"):
            np.testing.assert_allclose(getattr(a, f), getattr(b, f), rtol=0, atol=1e-12)
    assert bad >= 30  # the singular and the non-finite branches were taken


@pytest.mark.parametrize("change", ({}, {"leakage": 0.0}, {"dead_zone": 0.0}, {"adaptation_sign": -1},
                                    {"freeze_when_saturated": False}, {"damping_velocity": "reference"},
                                    {"integral": np.array([0.5, 0.5, 0.8, 0.0, 0.2, 0.5])},
                                    {"integral": np.full(6, 0.5), "freeze_when_saturated": False,
                                     "integral_limit": np.full(6, 0.01)}))
def test_asmc_step_compiled_equals_readable(vehicle, rng, change):
    """The controller's law and adaptation (asmc_kernels.asmc_step) on random states, references and
    bound estimates, saturated or not, for each switch of the bounded adaptation and with the
    integral surface (ξ at random, within its bound and outside it)."""
    from rov_hil.control.factory import make_controller
    from rov_hil.control.reference import ReferenceSample

    fast = make_controller("asmc", vehicle)
    with readable():
        slow = make_controller("asmc", vehicle)
    assert slow._kernel is None
    gains = replace(slow.gains, **change)
    fast.set_gains(gains)
    slow.set_gains(gains)
    for k in range(400):
        eta = np.r_[rng.uniform(-3, 3, 3), rng.uniform(-0.6, 0.6, 2), rng.uniform(-7, 7)]
        spread = 1e-3 if rng.uniform() < 0.3 else 0.3  # near the reference: inside the dead zone too
        nu = rng.normal(0, spread, 6)
        ref = ReferenceSample(eta + rng.normal(0, spread, 6), rng.normal(0, spread, 6), rng.normal(0, spread, 6))
        if k % 3 == 0:
            rho = (rng.uniform(0, 1, 3) * gains.rho_max).tolist()
            fast._rho, slow._rho = list(rho), list(rho)
        if k % 5 == 0 and gains.integral_on:  # ξ anywhere, clamped at its bound from the next tick on
            xi = np.where(gains.integral > 0, rng.normal(0, 0.2, 6), 0.0)
            for c in (fast, slow):
                c.state.xi = xi.copy()
        saturated = bool(rng.uniform() < 0.3)
        a = slow.update(0.0, 0.005, eta, nu, ref, saturated)
        b = fast.update(0.0, 0.005, eta, nu, ref, saturated)
        for x, y in ((a.tau_v, b.tau_v), (a.s, b.s), (a.rho, b.rho), (slow.rho, fast.rho),
                     (slow.state.xi, fast.state.xi)):
            np.testing.assert_allclose(y, x, rtol=0, atol=1e-12)
    if gains.integral_on:
        assert np.any(fast.state.xi != 0.0)  # the integral ran
        assert np.all(np.abs(gains.integral * fast.state.xi) <= gains.integral_limit + 1e-15)


def test_asmc_refuses_the_singularity_alike(vehicle):
    from rov_hil.control.factory import make_controller
    from rov_hil.control.reference import ReferenceSample
    from rov_hil.errors import SingularityError

    fast = make_controller("asmc", vehicle)
    with readable():
        slow = make_controller("asmc", vehicle)
    ref = ReferenceSample(np.zeros(6), np.zeros(6), np.zeros(6))
    for c in (fast, slow):
        rho = c.rho
        with pytest.raises(SingularityError, match="Euler-angle singularity"):
            c.update(0.0, 0.005, np.array([0.0, 0.0, 0.0, 0.0, np.pi / 2, 0.0]), np.zeros(6), ref)
        np.testing.assert_array_equal(c.rho, rho)


def test_isolation_tick_compiled_equals_readable(vehicle, rng):
    from rov_hil.allocation.effectiveness import effectiveness_matrix
    from rov_hil.allocation.isolation import IsolationSettings, ThrusterIsolation
    from rov_hil.model import VehicleModel

    th = vehicle.thrusters
    B = effectiveness_matrix(th.positions, th.axes)
    model = VehicleModel(vehicle.params)
    settings = IsolationSettings(window_s=0.2, confirm_s=0.02)
    fast = ThrusterIsolation(settings, model, B, th.time_constant)
    with readable():
        slow = ThrusterIsolation(settings, model, B, th.time_constant)
    assert slow._kernel is None
    healthy = np.ones(th.count, dtype=bool)
    eta, nu = rng.normal(0, 0.3, 6), rng.normal(0, 0.2, 6)
    for k in range(400):
        if k == 150:
            fast.reset()  # a restart in the middle: the filters start again from the vehicle
            slow.reset()
        eta = eta + rng.normal(0, 0.01, 6)
        nu = nu + rng.normal(0, 0.02, 6)
        u = rng.normal(0, 15, th.count)
        u[2] *= -1.0 if k > 250 else 1.0  # a sign flip later on gives the check something to find
        kf = fast.update(0.005, eta, nu, u, healthy)
        ks = slow.update(0.005, eta, nu, u, healthy)
        assert kf == ks
        np.testing.assert_allclose(fast.state.sums, slow.state.sums, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(fast.state.gains, slow.state.gains, rtol=0, atol=1e-12)
    assert np.any(fast.state.gains != 0.0)  # the solve ran
    assert fast.isolated == slow.isolated
    assert fast.lowest[1] == slow.lowest[1] and fast.lowest[0] == pytest.approx(slow.lowest[0], abs=1e-12)


def test_arm_forward_kinematics_and_sigma_bound_compiled_equal_readable(vehicle, rng):
    from rov_hil.arm import ArmGeometry, _sigma_min_lower_bound
    from rov_hil.arm_kernels import sigma_min_lower_bound
    from rov_hil.errors import SingularityError

    fast = ArmGeometry.from_config(vehicle)
    with readable():
        slow = ArmGeometry.from_config(vehicle)
    for _ in range(300):
        q = rng.uniform(-np.pi, np.pi, 6)
        try:
            eta_s, J_s = slow.forward_with_jacobian(q)
        except SingularityError:
            with pytest.raises(SingularityError):
                fast.forward_with_jacobian(q)
            continue
        eta_f, J_f = fast.forward_with_jacobian(q)
        np.testing.assert_allclose(eta_f, eta_s, rtol=0, atol=1e-12)
        np.testing.assert_allclose(J_f, J_s, rtol=0, atol=1e-12)
        np.testing.assert_allclose(fast.forward(q), slow.forward(q), rtol=0, atol=1e-12)
        Jt = slow.space_jacobian(q).T.copy()
        assert sigma_min_lower_bound(Jt) == pytest.approx(_sigma_min_lower_bound(Jt), rel=1e-12)
    assert sigma_min_lower_bound(np.zeros((6, 6))) == 0.0


def test_thruster_maps_compiled_equal_readable(vehicle, rng):
    from rov_hil.allocation.thruster_map import normalized_to_pwm, pwm_to_normalized

    m = vehicle.thrusters.thrust_map
    f = np.r_[rng.uniform(-80, 80, 300), 0.0, -0.0, m.max_forward, m.max_reverse, 1e-9, -1e-9, np.nan, np.inf]
    x = np.r_[rng.uniform(-1.5, 1.5, 300), 0.0, -0.0, 1.0, -1.0, np.nan, -np.inf]
    np.testing.assert_allclose(m.force_to_normalized(f), pwm_to_normalized(m.force_to_pwm(f)), rtol=0, atol=1e-12)
    np.testing.assert_allclose(m.normalized_to_force(x), m.pwm_to_force(normalized_to_pwm(x)), rtol=0, atol=1e-12)
    assert m.force_to_normalized(np.zeros(8)).tolist() == [0.0] * 8  # zero force is exactly neutral


def test_without_numba_the_stack_runs_its_readable_versions_with_a_note():
    """numba made unimportable in a fresh interpreter: a short circle still runs, every kernel user
    takes its readable route, and the fallback is logged."""
    import subprocess
    import sys

    code = (
        "import sys, logging; sys.modules['numba'] = None; logging.basicConfig(level=logging.WARNING)\n"
        "from rov_hil_app.jobs.simulate import SimOptions, run_simulation\n"
        "r = run_simulation(SimOptions(scenario='circle', duration=0.5))\n"
        "assert r.hardware.plant._kernel is None and r.hardware.sensors.arm.ik.geometry._ik is None\n"
        "assert r.core.estimator.core._kernels is None and r.core.isolation._kernel is None\n"
        "assert r.core.controller._kernel is None\n"
        "print('ticks', r.summary['ticks'])\n"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert "ticks 101" in p.stdout
    assert "the readable Python version runs instead" in p.stderr


@pytest.mark.parametrize("time_constant", (0.0, 0.05))
def test_thruster_bank_compiled_equals_readable(vehicle, rng, time_constant):
    from firmware_sim.thrusters import ThrusterBank
    from rov_hil.allocation.thruster_map import normalized_to_pwm

    m = vehicle.thrusters.thrust_map
    fast = ThrusterBank(m, time_constant, 8)
    with readable():
        slow = ThrusterBank(m, time_constant, 8)
    assert slow._kernels is None
    for k in range(300):
        c = rng.uniform(-1.3, 1.3, 8)
        c[rng.uniform(size=8) < 0.05] = np.nan
        fast.set_command(c)
        slow.set_command(c)
        np.testing.assert_array_equal(fast.command, slow.command)
        if k % 50 == 0:  # a fault or a test changes a thruster between commands
            fast.efficiency[k % 8] = slow.efficiency[k % 8] = rng.uniform(0, 1)
            fast.fault_factor = slow.fault_factor = np.where(rng.uniform(size=8) < 0.2, -1.0, 1.0)
        for _ in range(2):
            h = rng.uniform(0.001, 0.005)
            np.testing.assert_allclose(fast.advance(h), slow.advance(h), rtol=0, atol=1e-12)
    # and the static map against its numpy form
    expected = np.interp(normalized_to_pwm(slow.command), m.pwm, m.force) * slow.efficiency * slow.fault_factor
    np.testing.assert_allclose(slow.static_force(), expected, rtol=0, atol=1e-12)


@pytest.mark.parametrize("time_constant", (0.0, 0.05))
def test_vehicle_substeps_compiled_equal_readable(vehicle, rng, time_constant):
    """A tick's substeps in one compiled call (thruster lag, τ_v = B u, RK4, twice) against the loop of
    the readable thrusters and plant: the truth, ν̇, the thrust and the sensor samples."""
    from firmware_sim.inprocess import create
    from firmware_sim.truth import SimConditions
    from rov_hil.contract.messages import ImuSample, ThrusterCommand

    cond = replace(SimConditions.load("paper"), thruster_time_constant=time_constant)
    fast = create(vehicle, conditions=cond, seed=5, sensors="default")
    with readable():
        slow = create(vehicle, conditions=cond, seed=5, sensors="default")
    assert slow._substeps is None and (fast._substeps is not None or not jit.enabled())
    for hw in (fast, slow):
        hw.activate()
    for k in range(300):
        t = k * 0.005
        cmd = ThrusterCommand(t_sample=t, armed=1, normalized=rng.uniform(-0.4, 0.4, 8), force=np.zeros(8))
        if k == 150:  # a test weakens a thruster between commands
            fast.set_thruster_efficiency(2, 0.5)
            slow.set_thruster_efficiency(2, 0.5)
        a, b = fast.read(t, 0.005), slow.read(t, 0.005)
        np.testing.assert_allclose(np.r_[a.truth.eta, a.truth.nu, a.truth.thrust],
                                   np.r_[b.truth.eta, b.truth.nu, b.truth.thrust], rtol=0, atol=1e-12)
        assert [type(p) for p in a.imu + a.arm + a.depth] == [type(p) for p in b.imu + b.arm + b.depth]
        for p, q in zip(a.imu, b.imu):
            assert isinstance(p, ImuSample) and p.t_sample == q.t_sample
            np.testing.assert_allclose(np.r_[p.gyro, p.accel], np.r_[q.gyro, q.accel], rtol=0, atol=1e-12)
        fast.write(t, 0.005, cmd)
        slow.write(t, 0.005, cmd)
        np.testing.assert_allclose(fast.plant.nu_dot, slow.plant.nu_dot, rtol=0, atol=1e-12)
        assert fast.plant.t == slow.plant.t


def test_every_kernel_is_loaded_when_its_user_is_built_not_on_a_tick():
    """numba loads (or compiles) a kernel's machine code on its first call with each argument type:
    a call that came first on a loop's tick stalled that tick by the load (hundreds of ms on a busy
    host, enough for real-time runs to see late sensor data). In a fresh interpreter: build a run
    (zero duration), then fly one second — no kernel gains an argument type during the ticks."""
    import subprocess
    import sys

    code = (
        "import importlib, numba\n"
        "from rov_hil_app.jobs.simulate import SimOptions, run_simulation\n"
        "mods = ['firmware_sim.plant_kernels', 'firmware_sim.thruster_kernels', 'firmware_sim.inprocess_kernels',\n"
        "        'rov_hil.arm_kernels',\n"
        "        'rov_hil.estimation.filter_kernels', 'rov_hil.allocation.isolation_kernels',\n"
        "        'rov_hil.allocation.thruster_map_kernels', 'rov_hil.control.asmc_kernels']\n"
        "def sigs():\n"
        "    out = {}\n"
        "    for m in mods:\n"
        "        for k, v in vars(importlib.import_module(m)).items():\n"
        "            if isinstance(v, numba.core.registry.CPUDispatcher) and v.__module__ == m:\n"
        "                out[m + '.' + k] = [str(s) for s in v.signatures]\n"
        "    return out\n"
        "run_simulation(SimOptions(scenario='circle', duration=0.0))\n"
        "built = sigs()\n"
        "run_simulation(SimOptions(scenario='circle', duration=1.0, estimator='ekf'))\n"
        "flown = sigs()\n"
        "print('used', sum(1 for v in flown.values() if v))\n"
        "print('new', {k: v for k, v in flown.items() if v != built[k]})\n"
    )
    pytest.importorskip("numba")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert "new {}" in p.stdout, p.stdout
    used = int(p.stdout.split("used ")[1].split()[0])
    assert used >= 10, p.stdout  # the kernels really ran: plant, thrusters, arm, filter, isolation, map
