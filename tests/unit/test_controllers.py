import math
from dataclasses import replace

import numpy as np
import pytest

from rov_hil.control.asmc import adaptation_rate, project
from rov_hil.control.factory import make_controller
from rov_hil.control.gains import ASMCGains
from rov_hil.control.reference import Circle, PointToPoint, make_reference, quintic_blend
from rov_hil.control.sliding import sat
from rov_hil.errors import ConfigError, SingularityError


def random_case(rng, ref):
    eta = np.r_[rng.uniform(-2, 2, 3), rng.uniform(-0.6, 0.6, 2), rng.uniform(-3, 3)]
    nu = rng.normal(0, 0.4, 6)
    return eta, nu, ref.sample(rng.uniform(0, 20))


@pytest.mark.parametrize("damping", ["measured", "reference"])
@pytest.mark.parametrize("name", ["asmc", "smc"])
def test_body_frame_route_equals_earth_frame_route(vehicle, rng, name, damping):
    """Hot path (body frame, floats) and eq. 4 matrices (earth frame) give the same τ_v to 1e-12,
    with the damping of eq. 15 on the measured velocity (as printed) or on the reference's."""
    c = make_controller(name, vehicle)
    c.set_gains(c.gains.with_(damping_velocity=damping) if name == "asmc" else replace(c.gains, damping_velocity=damping))
    if name == "asmc":
        c._rho = [3.0, 1.5, 0.7]
    ref = make_reference("circle")
    for _ in range(30):
        eta, nu, r = random_case(rng, ref)
        a = c.tau_earth_route(eta, nu, r)
        b = c.update(0.0, 0.0, eta, nu, r).tau_v
        np.testing.assert_allclose(b, a, atol=1e-12 * (1 + np.abs(a).max()))


def test_sat_is_smooth_sign():
    x = np.array([-10.0, -0.01, 0.0, 0.01, 10.0])
    y = sat(x, 1000.0)
    np.testing.assert_allclose(y, np.sign(x), atol=1e-3 * 0 + 0.07)
    assert sat(0.0, 20.0) == 0.0
    assert abs(sat(1e6, 20.0)) < 1.0


def gains(**kw):
    base = dict(lam=np.ones(6), k_pd=np.ones(6), sat_slope=np.ones(6), adapt_gain_inv=np.array([0.5, 1.0, 2.0]),
                rho_initial=np.array([1.0, 0.5, 0.0]), rho_max=np.array([10.0, 10.0, 10.0]))
    base.update(kw)
    return ASMCGains(**base)


def test_adaptation_law_signs():
    phi = np.array([1.0, 0.2, 0.3])
    g = gains()
    np.testing.assert_allclose(adaptation_rate(g, 0.4, phi, g.rho_initial, False), 0.4 * phi / g.adapt_gain_inv)
    gp = g.with_(adaptation_sign=-1)
    np.testing.assert_allclose(adaptation_rate(gp, 0.4, phi, g.rho_initial, False), -0.4 * phi / g.adapt_gain_inv)


def test_dead_zone_leakage_and_freeze():
    phi = np.array([1.0, 0.2, 0.3])
    g = gains(dead_zone=0.5)
    assert np.all(np.asarray(adaptation_rate(g, 0.4, phi, g.rho_initial, False)) == 0.0)
    g = gains(leakage=0.1)
    rho = np.array([5.0, 0.5, 0.0])
    rate = adaptation_rate(g, 0.0, phi, rho, False)
    np.testing.assert_allclose(rate, [-0.4, 0.0, 0.0])  # −σ(ρ̂ − ρ̂_initial)
    g = gains(freeze_when_saturated=True)
    assert np.all(np.asarray(adaptation_rate(g, 1.0, phi, g.rho_initial, True)) <= 0.0)
    g = gains(freeze_when_saturated=False)
    assert np.all(np.asarray(adaptation_rate(g, 1.0, phi, g.rho_initial, True)) > 0.0)


def test_update_integrates_the_law_tested_above(vehicle, rng, monkeypatch):
    """ASMC.update steps ρ̂ by exactly adaptation_rate (explicit Euler), then projects: the readable
    update calls it; the compiled one (rov_hil.control.asmc_kernels) steps ρ̂ to the same values."""
    import rov_hil.control.asmc as asmc
    from rov_hil import jit

    calls = []
    law = asmc.adaptation_rate
    monkeypatch.setattr(asmc, "adaptation_rate", lambda *a: calls.append(a) or law(*a))
    fast = make_controller("asmc", vehicle)
    old = jit.set_enabled(False)
    try:
        c = make_controller("asmc", vehicle)
    finally:
        jit.set_enabled(old)
    ref = make_reference("circle")
    for k in range(5):
        rho0 = c.rho
        eta, nu = rng.normal(0, 0.3, 6), rng.normal(0, 0.2, 6)
        out = c.update(0.01 * k, 0.005, eta, nu, ref.sample(0.01 * k), saturated=bool(k % 2))
        np.testing.assert_array_equal(fast.update(0.01 * k, 0.005, eta, nu, ref.sample(0.01 * k),
                                                  saturated=bool(k % 2)).rho, out.rho)
        g, s_norm, phi, rho, saturated = calls[-1]
        assert g is c.gains and rho == rho0.tolist() and saturated == bool(k % 2)
        assert s_norm == pytest.approx(np.linalg.norm(out.s), rel=1e-12) and phi[0] == 1.0
        np.testing.assert_array_equal(out.rho, project(rho0 + 0.005 * np.asarray(law(g, s_norm, phi, rho, saturated)),
                                                       g.rho_max))
    assert len(calls) == 5


def test_projection_bounds():
    np.testing.assert_allclose(project([-1.0, 5.0, 20.0], np.array([10.0, 10.0, 10.0])), [0.0, 5.0, 10.0])


def test_gains_validation():
    with pytest.raises(ConfigError, match="rho_initial"):
        gains(rho_initial=np.array([20.0, 0, 0]))
    with pytest.raises(ConfigError, match="adaptation_sign"):
        gains(adaptation_sign=0)


def test_reset_restores_initial_estimates_not_zero(vehicle, rng):
    c = make_controller("asmc", vehicle)
    init = c.rho.copy()
    assert init[0] > 0
    ref = make_reference("point-to-point")
    for k in range(200):
        eta, nu, r = random_case(rng, ref)
        c.update(k * 0.005, 0.005, eta, nu, r)
    assert not np.allclose(c.rho, init)
    c.reset()
    np.testing.assert_array_equal(c.rho, init)


def test_estimates_grow_off_surface_and_shrink_with_printed_sign(vehicle):
    ref = make_reference("station-keeping")
    eta = np.array([0.3, 0.0, 0.0, 0.0, 0.0, 0.0])  # 30 cm off and moving away: ‖s‖, ‖e‖, ‖ė‖ > 0
    nu = np.array([0.1, 0.0, 0.0, 0.0, 0.0, 0.0])
    grown = make_controller("asmc", vehicle, adaptation_sign=+1)
    shrunk = make_controller("asmc", vehicle, adaptation_sign=-1)
    r0 = grown.rho.copy()
    for k in range(100):
        grown.update(k * 0.005, 0.005, eta, nu, ref.sample(0.0))
        shrunk.update(k * 0.005, 0.005, eta, nu, ref.sample(0.0))
    assert np.all(grown.rho > r0)  # corrected law: the bounds grow off the surface
    assert np.all(shrunk.rho <= r0) and shrunk.rho[0] < r0[0]  # printed law: they only shrink
    assert shrunk.rho[0] == 0.0  # ... down to the projection's floor


def test_singular_attitude_raises(vehicle):
    c = make_controller("asmc", vehicle)
    with pytest.raises(SingularityError):
        c.update(0, 0.005, np.array([0, 0, 0, 0, math.pi / 2, 0]), np.zeros(6), make_reference("station-keeping").sample(0))


def test_quintic_blend_derivatives():
    T = 8.0
    for t in np.linspace(0.1, 7.9, 20):
        h = 1e-5
        s, sd, sdd = quintic_blend(t, T)
        assert sd == pytest.approx((quintic_blend(t + h, T)[0] - quintic_blend(t - h, T)[0]) / (2 * h), rel=1e-6, abs=1e-9)
        assert sdd == pytest.approx((quintic_blend(t + h, T)[1] - quintic_blend(t - h, T)[1]) / (2 * h), rel=1e-5, abs=1e-8)
    assert quintic_blend(0, T) == (0.0, 0.0, 0.0) and quintic_blend(T, T) == (1.0, 0.0, 0.0)


@pytest.mark.parametrize("ref", [PointToPoint(np.zeros(6), np.array([3, 2.5, 2, 0, 0, 1.0]), 8.0), Circle()])
def test_reference_derivatives_consistent(ref):
    h = 1e-5
    for t in np.linspace(0.2, 20, 40):
        a, b = ref.sample(t - h), ref.sample(t + h)
        r = ref.sample(t)
        np.testing.assert_allclose(r.eta_dot, (b.eta - a.eta) / (2 * h), atol=1e-6)
        np.testing.assert_allclose(r.eta_ddot, (b.eta_dot - a.eta_dot) / (2 * h), atol=1e-5)


def test_circle_reference_is_the_papers_circle_after_the_blend():
    c = Circle(radius=3.0, speed=0.5, depth=1.0)
    r = c.sample(20.0)
    w = 0.5 / 3.0
    np.testing.assert_allclose(r.eta, [3 * math.cos(w * 20), 3 * math.sin(w * 20), 1.0, 0, 0, math.pi / 2 + w * 20])
    assert np.linalg.norm(r.eta_dot[:2]) == pytest.approx(0.5)
    np.testing.assert_allclose(c.sample(0.0).eta, np.zeros(6))


def test_paper_point_to_point_is_a_step_to_the_target_at_t0():
    target = np.array([3.0, 2.5, 2.0, 0.0, 0.0, 1.0])
    ref = make_reference("point-to-point", start=np.zeros(6), form="paper")
    for t in (0.0, 1e-9, 0.005, 3.0, 40.0):
        r = ref.sample(t)
        np.testing.assert_array_equal(r.eta, target)
        assert not r.eta_dot.any() and not r.eta_ddot.any()
    step = PointToPoint(np.zeros(6), target, 0.0, t0=2.0)  # the same step, later: the start pose before it
    np.testing.assert_array_equal(step.sample(1.999).eta, np.zeros(6))
    np.testing.assert_array_equal(step.sample(2.0).eta, target)
    # the shaped form is still the quintic: at the start pose at t = 0, the target after 8 s
    shaped = make_reference("point-to-point", start=np.zeros(6))
    np.testing.assert_array_equal(shaped.sample(0.0).eta, np.zeros(6))
    assert 0.0 < shaped.sample(4.0).eta[0] < 3.0
    np.testing.assert_array_equal(shaped.sample(8.0).eta, target)


def test_paper_circle_is_x_r_cos_wt_from_t0_with_the_vehicle_at_the_origin():
    R, V, w = 3.0, 0.5, 0.5 / 3.0
    ref = make_reference("circle", start=np.zeros(6), form="paper")
    for t in (0.0, 0.005, 1.0, 4.0, 7.9, 30.0):
        r = ref.sample(t)
        np.testing.assert_allclose(r.eta, [R * math.cos(w * t), R * math.sin(w * t), 1.0, 0.0, 0.0, math.pi / 2 + w * t],
                                   rtol=0, atol=1e-12)
        np.testing.assert_allclose(r.eta_dot, [-R * w * math.sin(w * t), R * w * math.cos(w * t), 0, 0, 0, w],
                                   rtol=0, atol=1e-12)
        np.testing.assert_allclose(r.eta_ddot[:2], [-R * w * w * math.cos(w * t), -R * w * w * math.sin(w * t)],
                                   rtol=0, atol=1e-12)
        assert np.linalg.norm(r.eta_dot[:2]) == pytest.approx(V, rel=1e-12)
    # the shaped form starts where the vehicle is and meets the same circle after its 8 s blend
    shaped = make_reference("circle", start=np.zeros(6))
    np.testing.assert_array_equal(shaped.sample(0.0).eta, np.zeros(6))
    np.testing.assert_allclose(shaped.sample(8.0).eta, ref.sample(8.0).eta, atol=1e-12)


def test_station_keeping_is_the_same_in_both_forms_and_an_unknown_form_is_refused():
    hold = np.array([0.1, 0.2, 0.3, 0.0, 0.0, 0.4])
    a = make_reference("station-keeping", start=hold).sample(5.0)
    b = make_reference("station-keeping", start=hold, form="paper").sample(5.0)
    np.testing.assert_array_equal(a.eta, b.eta)
    with pytest.raises(ValueError, match="reference form 'printed'"):
        make_reference("circle", form="printed")


def test_dead_zone_freezes_the_adaptation_inside_and_only_the_leakage_acts_there():
    phi = (1.0, 0.2, 0.3)
    g = gains(dead_zone=0.015)
    rho = [4.0, 1.0, 2.0]
    for s_norm in (0.0, 0.005, 0.0149999):
        assert adaptation_rate(g, s_norm, phi, rho, False) == (0.0, 0.0, 0.0)
    # at and above s_Δ the law of eq. 21 in full (not the excess over s_Δ)
    for s_norm in (0.015, 0.1):
        np.testing.assert_allclose(adaptation_rate(g, s_norm, phi, rho, False), s_norm * np.array(phi) / g.adapt_gain_inv,
                                   rtol=1e-15)
    # a controller inside the dead zone keeps ρ̂ exactly, tick after tick
    gl = gains(dead_zone=0.5, leakage=0.1)
    np.testing.assert_allclose(adaptation_rate(gl, 0.2, phi, rho, False),
                               -0.1 * (np.array(rho) - gl.rho_initial), rtol=1e-15)  # inside: leakage only


def test_leakage_pulls_the_estimates_to_their_initial_values_and_the_projection_still_bounds():
    dt, sigma, n = 0.005, 0.05, 4000  # 20 s
    g = gains(leakage=sigma, freeze_when_saturated=False)
    for start in ([9.0, 7.0, 3.0], [0.0, 0.0, 0.0]):  # from above and from below ρ̂_initial = (1, 0.5, 0)
        rho = np.array(start)
        for _ in range(n):  # ‖s‖ = 0: only the leakage; explicit Euler as ASMC.update
            rho = project(rho + dt * np.asarray(adaptation_rate(g, 0.0, (1.0, 0.0, 0.0), rho.tolist(), False)), g.rho_max)
        expected = g.rho_initial + (np.array(start) - g.rho_initial) * (1 - sigma * dt) ** n  # closed form
        np.testing.assert_allclose(rho, expected, rtol=1e-9)
        assert np.all(np.abs(rho - g.rho_initial) <= 0.37 * np.abs(np.array(start) - g.rho_initial) + 1e-12)
    # a steady ‖s‖ ≥ s_Δ: ρ̂ settles at ρ̂_initial + c⁻¹‖s‖φ/σ where that is below ρ_max, at ρ_max where not
    phi, s_norm = (1.0, 0.2, 0.3), 0.04
    g = gains(leakage=sigma, dead_zone=0.01, adapt_gain_inv=np.array([0.2, 0.05, 0.5]), freeze_when_saturated=False)
    rho = g.rho_initial.copy()
    for _ in range(40000):  # 200 s, ten time constants 1/σ
        rho = project(rho + dt * np.asarray(adaptation_rate(g, s_norm, phi, rho.tolist(), False)), g.rho_max)
        assert np.all(rho <= g.rho_max) and np.all(rho >= 0.0)
    settle = g.rho_initial + s_norm * np.array(phi) / g.adapt_gain_inv / sigma  # (1.0 + 4, 0.5 + 3.2, 0 + 0.48)
    np.testing.assert_allclose(rho, settle - (settle - g.rho_initial) * (1 - sigma * dt) ** 40000, rtol=1e-9)
    assert np.all(settle < g.rho_max)
    g = g.with_(adapt_gain_inv=np.array([0.01, 0.05, 0.5]))  # c⁻¹‖s‖/σ = 80 > ρ_max = 10 for ρ̂0
    rho = g.rho_initial.copy()
    for _ in range(40000):
        rho = project(rho + dt * np.asarray(adaptation_rate(g, s_norm, phi, rho.tolist(), False)), g.rho_max)
    assert rho[0] == g.rho_max[0]


@pytest.mark.parametrize("field", ["dead_zone", "leakage"])
@pytest.mark.parametrize("value", [-0.01, math.nan, math.inf])
def test_dead_zone_and_leakage_must_be_finite_and_non_negative(field, value):
    with pytest.raises(ConfigError, match=f"asmc {field} must be a finite number ≥ 0"):
        gains(**{field: value})
    with pytest.raises(ConfigError, match=field):
        gains().with_(**{field: value})  # as the parameter protocol sets them live


def test_dead_zone_and_leakage_are_read_from_the_vehicle_file_and_checked_there(tmp_path):
    from rov_hil.config import find_config, load_vehicle
    from rov_hil.control.factory import make_controller as make
    from rov_hil.runtime.assembly import check_vehicle

    text = find_config("bluerov2_heavy", "vehicles")[1]
    for line, value in (("dead_zone", "0.02"), ("leakage", "0.03")):
        lines = [f"{line} = {value}" if ln.startswith(f"{line} =") else ln for ln in text.splitlines()]
        path = tmp_path / f"{line}.toml"
        path.write_text("\n".join(lines) + "\n")
        assert getattr(make("asmc", load_vehicle(str(path))).gains, line) == float(value)
        bad = tmp_path / f"{line}_bad.toml"
        bad.write_text("\n".join(f"{line} = -1.0" if ln.startswith(f"{line} =") else ln for ln in text.splitlines()) + "\n")
        with pytest.raises(ConfigError, match=f"control.asmc.{line}"):
            check_vehicle(load_vehicle(str(bad)))


@pytest.mark.parametrize("name", ["asmc", "smc"])
def test_the_damping_term_differs_by_d_times_the_velocity_difference(vehicle, rng, name):
    """τ_v(reference) − τ_v(measured) = D(ν)(ν_r − ν) in the body frame: the one term that changes."""
    from rov_hil.control.body_form import NominalTerms, SlidingTerms

    measured = make_controller(name, vehicle)
    reference = make_controller(name, vehicle)
    reference.set_gains(replace(reference.gains, damping_velocity="reference"))
    nom = NominalTerms.from_model(measured.model)
    ref = make_reference("circle")
    for _ in range(20):
        eta, nu, r = random_case(rng, ref)
        diff = reference.update(0.0, 0.0, eta, nu, r).tau_v - measured.update(0.0, 0.0, eta, nu, r).tau_v
        lam = measured.gains.lam.tolist()
        st = SlidingTerms(nom, eta.tolist(), nu.tolist(), r.eta.tolist(), r.eta_dot.tolist(), r.eta_ddot.tolist(), lam)
        J = measured.model.earth_frame(eta, nu).J
        nu_r = np.linalg.solve(J, np.asarray(r.eta_dot) - measured.gains.lam * np.asarray(st.e))  # ν_r = J⁻¹ η̇_r
        d = (np.asarray(nom.d_lin) + np.asarray(nom.d_quad) * np.abs(nu))
        np.testing.assert_allclose(diff, d * (nu_r - nu), atol=1e-9 * (1 + np.abs(d * nu).max()))
        assert np.abs(diff).max() > 0.0


def test_a_damping_velocity_other_than_measured_or_reference_is_refused(vehicle):
    from rov_hil.control.gains import SMCGains

    c = make_controller("smc", vehicle)
    with pytest.raises(ConfigError, match="smc damping_velocity must be one of measured, reference, got 'actual'"):
        replace(c.gains, damping_velocity="actual")
    with pytest.raises(ConfigError, match="asmc damping_velocity must be one of measured, reference"):
        gains(damping_velocity="nu")
    assert SMCGains.__dataclass_fields__["damping_velocity"].default == "measured"  # the paper's eq. 15


# --- the integral surface s = ė + Λe + Λ_I ξ -----------------------------------------------------
def test_integral_surface_adds_lambda_i_xi_to_s_and_the_earth_route_agrees(vehicle, rng):
    """With ξ ≠ 0 the surface is s = ė + Λe + Λ_I ξ (against the same controller without integral
    action), and the body-frame law equals the earth-frame matrices of eq. 4 with η̇_r, η̈_r of the
    integral surface, to 1e-12."""
    on = make_controller("asmc", vehicle)
    assert on.gains.integral_on  # the vehicle's default
    off = make_controller("asmc", vehicle)
    off.set_gains(off.gains.with_(integral=np.zeros(6)))
    ref = make_reference("circle")
    for _ in range(30):
        eta, nu, r = random_case(rng, ref)
        xi = rng.uniform(-1, 1, 6) * 0.9 * np.array(on.gains.xi_limit)  # within its bound: dt = 0 keeps it
        on.state.xi = xi.copy()
        a = on.tau_earth_route(eta, nu, r)
        out = on.update(0.0, 0.0, eta, nu, r)  # dt = 0: no adaptation, no integration
        np.testing.assert_allclose(out.tau_v, a, atol=1e-12 * (1 + np.abs(a).max()))
        np.testing.assert_allclose(out.s, off.update(0.0, 0.0, eta, nu, r).s + on.gains.integral * xi, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(on.state.xi, xi)


def test_integrate_error_clamps_freezes_while_saturated_and_keeps_a_bad_step_out():
    from rov_hil.control.asmc import integrate_error

    g = gains(integral=np.array([1.0, 1.0, 2.0, 0.0, 1.0, 1.0]), integral_limit=np.full(6, 0.1))
    xi = [0.0, 0.05, 0.0, 0.0, -0.099, 0.02]
    e = [1.0, 100.0, -1.0, 5.0, -1.0, math.nan]
    out = integrate_error(g, xi, e, 0.01, saturated=False)
    # ξ + dt e; clamped at 0.1/Λ_I; Λ_I = 0 keeps 0; a NaN error keeps the previous ξ
    assert out == [0.01, 0.1, -0.01, 0.0, -0.1, 0.02]
    assert integrate_error(g, xi, e, 0.01, saturated=True) == xi  # anti-windup, as ρ̂
    free = g.with_(freeze_when_saturated=False)
    assert integrate_error(free, xi, e, 0.01, saturated=True) == out
    # an infinite error is not a step: ξ stays where it was (it would jump to its bound)
    assert integrate_error(g, [0.0, 0.03] + [0.0] * 4, [math.inf, -math.inf, 0.0, 0.0, 0.0, 0.0], 0.01, False) \
        == [0.0, 0.03] + [0.0] * 4


def test_integral_empties_at_a_mode_change_and_a_reset_and_keeps_rho(vehicle, rng):
    c = make_controller("asmc", vehicle)
    ref = make_reference("station-keeping")
    for k in range(100):
        eta, nu, r = random_case(rng, ref)
        c.update(k * 0.005, 0.005, eta, nu, r)
    assert np.any(c.state.xi != 0.0)
    assert np.all(np.abs(c.gains.integral * c.state.xi) <= c.gains.integral_limit + 1e-15)
    rho = c.rho.copy()
    c.on_mode_change()
    np.testing.assert_array_equal(c.state.xi, np.zeros(6))
    np.testing.assert_array_equal(c.rho, rho)
    # on the reference with no error rate, s is zero again: nothing of the old integral is left
    ref0 = make_reference("station-keeping").sample(0.0)
    np.testing.assert_array_equal(c.update(2.0, 0.0, ref0.eta, np.zeros(6), ref0).s, np.zeros(6))
    eta, nu, r = random_case(rng, ref)
    c.update(1.0, 0.005, eta, nu, r)
    assert np.any(c.state.xi != 0.0)
    c.reset()
    np.testing.assert_array_equal(c.state.xi, np.zeros(6))
    np.testing.assert_array_equal(c.rho, c.gains.rho_initial)


def test_integral_gains_set_live_keep_the_integral_s_share_within_the_new_limit(vehicle, rng):
    c = make_controller("asmc", vehicle)
    c.state.xi = np.full(6, 0.02)
    c.set_gains(c.gains.with_(integral_limit=np.full(6, 0.009)))  # |ξ| ≤ 0.009 / 2.25 = 0.004
    np.testing.assert_allclose(c.state.xi, 0.004, rtol=1e-15)
    c.set_gains(c.gains.with_(integral=np.full(6, 4.5)))  # Λ_I doubled: ξ halved, Λ_I ξ (its share of s) kept
    np.testing.assert_allclose(c.gains.integral * c.state.xi, 2.25 * 0.004, rtol=1e-15)
    c.set_gains(c.gains.with_(integral=np.r_[np.zeros(3), np.full(3, 4.5)]))  # translation off: ξ there 0
    np.testing.assert_array_equal(c.state.xi[:3], 0.0)


@pytest.mark.parametrize("value", [[-0.1] + [0.0] * 5, [math.nan] * 6, [1.0] * 5])
def test_integral_gains_must_be_six_finite_non_negative_numbers(value):
    for field in ("integral", "integral_limit"):
        with pytest.raises(ConfigError, match=f"asmc {field} must be 6 finite numbers ≥ 0"):
            gains(**{field: np.array(value)})


def test_the_integral_removes_the_standing_error_a_constant_force_leaves(vehicle):
    """Station keeping on the nominal model (the true state, no noise) against a constant 6 N surge
    force: without integral action the robust term holds it at a standing error; with the default
    Λ_I the error goes to zero and ρ̂ ends where it ends without it."""
    from rov_hil.kinematics import jacobian
    from rov_hil.model import VehicleModel

    model = VehicleModel(vehicle.params)
    ref = make_reference("station-keeping")
    force = np.array([6.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    ends = {}
    for name, lam_i in (("off", np.zeros(6)), ("on", None)):
        c = make_controller("asmc", vehicle)
        if lam_i is not None:
            c.set_gains(c.gains.with_(integral=lam_i))
        eta, nu, dt = np.zeros(6), np.zeros(6), 0.005
        for k in range(int(60 / dt)):  # semi-implicit Euler on M ν̇ = τ + d − C ν − D ν − g
            tau = c.update(k * dt, dt, eta, nu, ref.sample(k * dt)).tau_v
            nu = nu + dt * model.acceleration(eta, nu, tau + force)
            eta = eta + dt * (jacobian(eta) @ nu)
        ends[name] = (abs(eta[0]), c.rho[0])
    assert ends["off"][0] > 1e-3  # a standing error of millimetres
    assert ends["on"][0] < 0.05 * ends["off"][0]
    assert ends["on"][1] == pytest.approx(ends["off"][1], rel=0.2)
