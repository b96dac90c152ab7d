"""Closed-loop acceptance of the core: the paper's experiments in-process, lockstep."""

import json
import math

import numpy as np
import pytest

from firmware_sim.faults import Fault
from rov_hil_app.cli import main
from rov_hil_app.jobs.simulate import SimOptions, run_simulation
from rov_hil_app.report.metrics import position_error
from rov_hil.runtime.timeseries import columns, read_csv

REQUIRED = "t,x,y,z,phi,theta,psi,x_d,y_d,z_d,phi_d,theta_d,psi_d,u1,u2,u3,u4,u5,u6,u7,u8,rho0,rho1,rho2".split(",")


def check_point_to_point(ts, vehicle):
    t = ts["t"]
    late = t >= 10.0
    target = np.array([3.0, 2.5, 2.0])
    dist = np.sqrt((ts["x"] - target[0]) ** 2 + (ts["y"] - target[1]) ** 2 + (ts["z"] - target[2]) ** 2)
    yaw = np.abs(np.angle(np.exp(1j * (ts["psi"] - 1.0))))
    assert dist[late].max() <= 0.05, f"distance to target after 10 s: {dist[late].max():.4f} m"
    assert math.degrees(yaw[late].max()) <= 1.0, f"yaw error after 10 s: {math.degrees(yaw[late].max()):.3f}°"
    last = t >= t[-1] - 10.0
    rms = float(np.sqrt(np.mean(dist[last] ** 2)))
    assert rms <= 0.01, f"RMS position error over the last 10 s: {rms * 1000:.2f} mm"
    u = np.column_stack([ts[f"u{i}"] for i in range(1, 9)])
    assert u.max() <= vehicle.thrusters.thrust_map.max_forward + 1e-9
    assert u.min() >= vehicle.thrusters.thrust_map.max_reverse - 1e-9


@pytest.mark.parametrize("seed", [0, 7])
def test_point_to_point_asmc(vehicle, seed):
    res = run_simulation(SimOptions(scenario="point-to-point", seed=seed))
    check_point_to_point(res.timeseries.frame(), vehicle)


def check_circle(ts):
    t = ts["t"]
    ep = position_error(ts)
    assert ep[t >= 10].max() <= 0.05, f"circle error after 10 s: {ep[t >= 10].max():.4f} m"
    rms = float(np.sqrt(np.mean(ep[t >= 15] ** 2)))
    assert rms <= 0.02, f"circle RMS after 15 s: {rms * 1000:.2f} mm"
    # the reference really is the paper's circle there: R = 3 m, ψ_d = π/2 + ωt
    late = t >= 10
    np.testing.assert_allclose(np.hypot(ts["x_d"][late], ts["y_d"][late]), 3.0, atol=1e-9)


def test_circle_asmc():
    res = run_simulation(SimOptions(scenario="circle", seed=3))
    check_circle(res.timeseries.frame())


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(10))
def test_all_seeds(vehicle, seed):
    check_point_to_point(run_simulation(SimOptions(scenario="point-to-point", seed=seed)).timeseries.frame(), vehicle)
    check_circle(run_simulation(SimOptions(scenario="circle", seed=seed)).timeseries.frame())


def test_paper_reference_point_to_point_steps_from_the_origin(vehicle, tmp_path, capsys):
    """The paper's form through the command line: the target from t = 0, the vehicle at the origin.

    Under the thrust limits the step saturates the thrusters from the first tick (docs/control.md
    has what the ASMC does with it: it does not reach the target)."""
    out = tmp_path / "p2p"
    main(["sim", "--scenario", "point-to-point", "--reference", "paper", "--duration", "3", "--no-plots",
          "--out", str(out)])
    assert "point-to-point (paper reference)" in capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    assert summary["reference"] == "paper" and summary["controller"] == "asmc"
    ts = read_csv(out / "timeseries.csv")
    target = [3.0, 2.5, 2.0, 0.0, 0.0, 1.0]
    for c, v in zip(("x_d", "y_d", "z_d", "phi_d", "theta_d", "psi_d"), target):
        assert np.all(ts[c] == v), c  # a step: the target from the first tick on
    assert abs(ts["x"][0]) + abs(ts["y"][0]) + abs(ts["z"][0]) < 1e-3 and abs(ts["psi"][0]) < 1e-3
    u = np.column_stack([ts[f"u{i}"] for i in range(1, 9)])
    assert u.max() <= vehicle.thrusters.thrust_map.max_forward + 1e-9
    assert u.min() >= vehicle.thrusters.thrust_map.max_reverse - 1e-9
    assert ts["saturated"][1:20].all()  # the step asks for more than the thrusters give, at once


def test_paper_reference_point_to_point_is_reached_by_the_pid():
    """The baseline without the model's feed-forward reaches the stepped target (docs/control.md: 13.8 s)."""
    res = run_simulation(SimOptions(scenario="point-to-point", reference="paper", controller="pid", duration=20.0))
    m = res.summary["metrics"]
    assert not math.isnan(m["time_to_reach_s"]) and m["time_to_reach_s"] < 20.0  # within 5 cm / 1° to the end


def test_paper_reference_circle_from_t0_with_the_vehicle_at_the_origin():
    res = run_simulation(SimOptions(scenario="circle", reference="paper", duration=3.0, seed=3))
    ts = res.timeseries.frame()
    t, w = ts["t"], 0.5 / 3.0
    np.testing.assert_allclose(ts["x_d"], 3.0 * np.cos(w * t), rtol=0, atol=1e-12)
    np.testing.assert_allclose(ts["y_d"], 3.0 * np.sin(w * t), rtol=0, atol=1e-12)
    np.testing.assert_allclose(ts["psi_d"], math.pi / 2 + w * t, rtol=0, atol=1e-12)
    assert np.hypot(ts["x"][0], ts["y"][0]) < 1e-3  # the vehicle starts at the origin, 3 m off the circle
    assert position_error(ts)[0] > 3.0
    assert res.summary["reference"] == "paper"


def test_smc_with_the_damping_on_the_reference_velocity_holds_a_seed_the_printed_form_tumbles(vehicle, tmp_path):
    """Seed 2 point-to-point: with eq. 15's D_0η η̇ the SMC's pitch oscillates and the vehicle tumbles
    (docs/control.md, "The damping term"); with D_0η η̇_r the same run passes the acceptance."""
    from rov_hil.config import DEFAULT_VEHICLE, find_config

    _, text = find_config(DEFAULT_VEHICLE, "vehicles")
    smc = text.index("[control.smc]")
    head, tail = text[:smc], text[smc:]
    assert tail.count('damping_velocity = "measured"') == 1
    path = tmp_path / "reference_damping.toml"
    path.write_text(head + tail.replace('damping_velocity = "measured"', 'damping_velocity = "reference"'))
    res = run_simulation(SimOptions(scenario="point-to-point", controller="smc", seed=2, vehicle=str(path)))
    assert res.core.controller.gains.damping_velocity == "reference"
    check_point_to_point(res.timeseries.frame(), vehicle)


def test_printed_adaptation_sign_fails_where_the_corrected_one_holds(vehicle):
    """Erratum of eq. 21: with the printed sign ρ̂ shrinks to zero and the bounds are missed."""
    paper = run_simulation(SimOptions(scenario="point-to-point", seed=0, adaptation_sign="paper"))
    corrected = run_simulation(SimOptions(scenario="point-to-point", seed=0, adaptation_sign="corrected"))
    tp, tc = paper.timeseries.frame(), corrected.timeseries.frame()
    assert np.all(np.diff(tp["rho0"]) <= 1e-15) and tp["rho0"][-1] == 0.0
    assert tc["rho0"][-1] > 10 * tc["rho0"][0]
    check_point_to_point(tc, vehicle)
    with pytest.raises(AssertionError):
        check_point_to_point(tp, vehicle)
    mp, mc = paper.summary["metrics"], corrected.summary["metrics"]
    assert mp["rms_position_last_10s_m"] > 3 * mc["rms_position_last_10s_m"]


@pytest.mark.slow  # a soak: ten simulated minutes, about a minute of this host
def test_ten_minute_station_keeping_keeps_estimates_bounded(vehicle):
    res = run_simulation(SimOptions(scenario="station-keeping", seed=2, duration=600.0, estimator="truth"))
    ts = res.timeseries.frame()
    rho = np.column_stack([ts["rho0"], ts["rho1"], ts["rho2"]])
    rho_max = res.core.controller.gains.rho_max
    assert np.all(np.isfinite(rho)) and np.all(rho >= 0) and np.all(rho <= rho_max + 1e-12)
    # grew while off the surface at the start
    assert rho[2000, 0] > rho[0, 0]
    # still holding station at the end of the ten minutes
    last = ts["t"] >= 540
    assert float(np.sqrt(np.mean(position_error(ts)[last] ** 2))) <= 0.015


@pytest.mark.slow  # two simulated minutes: 20-60 s of this host
def test_station_keeping_estimates_settle_below_the_projection_bound(vehicle):
    """With the disturbance on, the default dead zone and σ-leakage hold ρ̂ below ρ_max: the robust term
    runs on its estimate, not on the prior bound. The sweep's seed 0: with the dead zone at 0.01 and no
    leakage (the defaults before), ρ̂0 of this run reaches ρ_max at t = 48 s and stays there."""
    from rov_hil_app.jobs.sweep import SWEEP_VARIATION

    res = run_simulation(SimOptions(scenario="station-keeping", seed=0, duration=120.0, vary=SWEEP_VARIATION))
    ts = res.timeseries.frame()
    gains = res.core.controller.gains
    assert gains.dead_zone > 0 and gains.leakage > 0  # the defaults this holds for
    rho = np.column_stack([ts["rho0"], ts["rho1"], ts["rho2"]])
    assert np.all(rho.max(axis=0) < gains.rho_max), f"peak ρ̂ {rho.max(axis=0)} against ρ_max {gains.rho_max}"
    assert res.summary["metrics"]["rho_time_at_max_s"] == [0.0, 0.0, 0.0]
    assert rho[-1, 0] > 10 * rho[0, 0]  # it did adapt: grown from its initial value
    assert res.summary["acceptance"]["rms_position_last_10s"]["pass"] is True


def lyapunov_run(vehicle, sign, integral=True):
    from rov_hil.control.factory import make_controller
    from rov_hil.control.reference import StationKeeping
    from rov_hil.control.sliding import lyapunov
    from rov_hil_app.hardware import load_backend
    from rov_hil.estimation.truth import TruthEstimator
    from rov_hil.runtime.core import ControlCore

    import dataclasses

    vehicle = dataclasses.replace(vehicle, thrust_slew_n_s=1e6)  # ideal thrusters: eq. 22 knows no slew limit
    ctrl = make_controller("asmc", vehicle, adaptation_sign=sign)
    # eq. 22 is the proof of eq. 21 as such: the σ-leakage adds −σ Σ c_i ρ̃_i (ρ̂_i − ρ̂_i,0) to V̇, and a dead
    # zone drops the cancelling term inside it; neither is sign-definite (docs/control.md), so both are off here
    ctrl.set_gains(ctrl.gains.with_(dead_zone=0.0, leakage=0.0))
    if not integral:  # the paper's surface; the integral one (the default) keeps s = η̇ − η̇_r, so eq. 22 holds alike
        ctrl.set_gains(ctrl.gains.with_(integral=np.zeros(6)))
    assert ctrl.gains.integral_on == integral
    hw = load_backend("inprocess")(vehicle, conditions="ideal", seed=0, eta0=np.array([0.1, -0.05, 0.08, 0, 0, 0.1]))
    core = ControlCore(vehicle, ctrl, StationKeeping(np.zeros(6)), TruthEstimator())
    hw.configure(); hw.activate(); core.arm()
    dt = 1.0 / vehicle.control_rate_hz
    rho_true = ctrl.gains.rho_max  # δ ≡ 0 here, so any ρ ≥ 0 satisfies the bound (9); take ρ_max
    V, sat = [], []
    for k in range(1000):
        t = k * dt
        inp = hw.read(t, dt)
        out = core.update(t, dt, inp)
        terms = ctrl.model.earth_frame(inp.truth.eta, inp.truth.nu)
        V.append(lyapunov(terms, core.last["s"], ctrl.rho - rho_true, ctrl.gains.adapt_gain_inv))
        sat.append(out.saturated)
        hw.write(t, dt, out.command)
    return np.array(V), sat


def test_the_integral_surface_holds_station_tighter_with_the_estimates_below_their_bound(vehicle, tmp_path):
    """The default surface s = ė + Λe + Λ_I∫e against the paper's (Λ_I = 0), the sweep's seed 0: the
    integral holds the sea's constant part that the paper's surface leaves as a standing error, while
    ρ̂ settles where it settles without it, below ρ_max (docs/control.md, "Integral action")."""
    from rov_hil.config import find_config
    from rov_hil_app.jobs.sweep import SWEEP_VARIATION

    text = find_config("bluerov2_heavy", "vehicles")[1]
    line = next(ln for ln in text.splitlines() if ln.startswith("integral_1_s2 ="))
    paper = tmp_path / "paper_surface.toml"
    paper.write_text(text.replace(line, "integral_1_s2 = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]"))
    rms, rho = {}, {}
    for name, v in (("integral", "bluerov2_heavy"), ("paper", str(paper))):
        res = run_simulation(SimOptions(scenario="station-keeping", seed=0, duration=60.0, vehicle=v, vary=SWEEP_VARIATION))
        assert res.core.controller.gains.integral_on == (name == "integral")
        ts = res.timeseries.frame()
        rms[name] = float(np.sqrt(np.mean(position_error(ts)[ts["t"] >= 15.0] ** 2)))
        rho[name] = ts["rho0"][-1]
        assert res.summary["metrics"]["rho_time_at_max_s"] == [0.0, 0.0, 0.0]
    assert rms["integral"] < 0.5 * rms["paper"], rms
    assert rho["integral"] == pytest.approx(rho["paper"], rel=0.05)


@pytest.mark.parametrize("integral", [True, False], ids=["integral-surface", "paper-surface"])
def test_lyapunov_function_decreases_without_saturation(vehicle, integral):
    """V = ½ sᵀ M_0η s + ½ Σ c_i ρ̃_i² (eq. 22), ρ̃ = ρ̂ − ρ, along a closed-loop run: exact model, no
    disturbance, ideal thrusters, a small offset (no saturation); on the integral surface too."""
    V, sat = lyapunov_run(vehicle, +1, integral)
    assert not any(sat)
    assert V[-1] < V[0]
    s_part0 = V[0] - V[-1]
    assert s_part0 > 0
    # non-increasing tick by tick, up to the discretization of a 200 Hz loop
    assert np.all(np.diff(V) <= 1e-9 * V[0]), f"largest increase {np.diff(V).max():.3g} (V0 {V[0]:.3g})"
    # with the printed sign ρ̂ moves away from every valid bound and V rises
    Vp, _ = lyapunov_run(vehicle, -1, integral)
    assert np.max(np.diff(Vp)) > 0


def test_cli_sim_writes_timeseries_summary_and_figures(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["sim", "--scenario", "circle", "--duration", "4", "--seed", "1", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "circle with asmc" in printed and str(out) in printed
    ts = read_csv(out / "timeseries.csv")
    header = (out / "timeseries.csv").read_text().splitlines()[0].split(",")
    assert header[: len(REQUIRED)] == REQUIRED and header == columns(8)
    assert len(ts["t"]) == 801 and ts["t"][1] == pytest.approx(0.005)
    assert not np.isnan(ts["rho0"]).any()
    summary = json.loads((out / "summary.json").read_text())
    for k in ("metrics", "acceptance", "real_time_factor", "seed"):
        assert k in summary
    for f in ("fig3_position.png", "fig4_attitude.png", "fig5_xy_time.png", "fig6_plane.png", "thrust.png", "rho.png"):
        assert (out / f).stat().st_size > 5000


def test_cli_sim_writes_the_flight_log_of_every_tick_by_default(tmp_path, capsys):
    """``rov-hil sim`` writes flight.mcap beside its outputs: every tick on the project's channels and
    Foxglove's, readable with the ``mcap`` package's reader; ``--no-flight-log`` writes none."""
    import time

    from flight_checks import foxglove_view
    from rov_hil.runtime.recorder import TOPICS, read_log

    out = tmp_path / "run"
    started_ns = time.time_ns()
    assert main(["sim", "--scenario", "circle", "--duration", "2", "--no-plots", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["files"] == ["timeseries.csv", "timeseries.schema.json", "summary.json", "flight.mcap"]
    assert "flight.mcap" in capsys.readouterr().out.splitlines()[-1]
    ticks = summary["ticks"]
    assert ticks == 401
    fl = summary["loop"]["flight_log"]
    assert {k: fl[k] for k in ("path", "written", "dropped", "error")} == {
        "path": str(out / "flight.mcap"), "written": ticks, "dropped": 0, "error": None}
    assert 0 <= fl["waited"] <= ticks  # lossless: the loop may have waited for the writer, never dropped
    log = read_log(out / "flight.mcap")
    assert log.complete
    for topic in TOPICS:
        assert len(log.topic(topic)) == ticks, topic
    assert [r["ticks"] for r in log.topic("/control/status")] == list(range(1, ticks + 1))  # no hole, no repeat
    assert log.metadata["rov_hil"]["scenario"] == "circle"
    view = foxglove_view(out / "flight.mcap", started_ns)
    for topic in ("/tf/estimate", "/tf/truth", "/tf/reference", "/state/estimate", "/control/status"):
        assert len(view["log_times"][topic]) == ticks, topic
    assert view["schemas"]["/tf/truth"] == view["schemas"]["/tf/reference"] == "foxglove.FrameTransform"
    # the last transform is the last estimate: the log holds the run to its end
    eta = log.topic("/state/estimate")[-1]["eta"]
    assert log.topic("/tf/estimate")[-1]["translation"] == {"x": eta[0], "y": eta[1], "z": eta[2]}

    bare = tmp_path / "bare"
    assert main(["sim", "--duration", "0.5", "--no-plots", "--no-flight-log", "--out", str(bare)]) == 0
    assert not (bare / "flight.mcap").exists()
    bare_summary = json.loads((bare / "summary.json").read_text())
    assert bare_summary["files"] == ["timeseries.csv", "timeseries.schema.json", "summary.json"]
    assert "flight_log" not in bare_summary["loop"]
    assert "flight.mcap" not in capsys.readouterr().out


def test_cli_rho_columns_empty_for_non_adaptive(tmp_path):
    out = tmp_path / "pid"
    assert main(["sim", "--controller", "pid", "--duration", "1", "--no-plots", "--out", str(out)]) == 0
    ts = read_csv(out / "timeseries.csv")
    assert np.isnan(ts["rho0"]).all() and not np.isnan(ts["x"]).any()


def test_cli_without_out_makes_a_fresh_folder(capsys):
    assert main(["sim", "--duration", "0.5", "--no-plots"]) == 0
    line = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("wrote ")][0]
    import pathlib
    folder = pathlib.Path(line.split()[1].rstrip("/"))
    assert (folder / "timeseries.csv").exists()


def test_bad_vehicle_config_is_a_clear_error(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    from rov_hil.config import config_root
    good = config_root().joinpath("vehicles", "bluerov2_heavy.toml").read_text()
    bad.write_text(good.replace("mass_kg = 13.5", "mass_kg = -3"))
    assert main(["sim", "--vehicle", str(bad), "--duration", "0.1", "--no-plots", "--out", str(tmp_path / "o")]) == 2
    assert "mass_kg" in capsys.readouterr().err


def test_failed_thruster_station_keeping_on_seven(vehicle):
    """A thruster dies at t = 5 s; its status bit drops, the allocator re-solves on seven thrusters
    and the vehicle keeps station within 10 cm (paper conditions: disturbance, model error)."""
    res = run_simulation(SimOptions(scenario="station-keeping", seed=4, duration=40.0,
                                    faults=(Fault("thruster_dead", 5.0, target=1),)))
    ts = res.timeseries.frame()
    assert res.core.counters.reallocations == 1
    late = ts["t"] >= 5.0
    assert np.all(np.abs(ts["u2"][ts["t"] >= 5.6]) < 1e-3)  # the dead thruster's thrust has decayed (lag)
    assert np.all(ts["u_cmd2"][ts["t"] >= 5.05] == 0.0)  # the allocator no longer asks the dead one
    assert position_error(ts)[late].max() <= 0.10
