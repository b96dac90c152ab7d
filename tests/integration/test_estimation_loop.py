"""The estimator's closed-loop acceptance: the controller acts on the EKF's estimate of the
simulated arm, IMU and depth sensors (paper conditions)."""

import math

import numpy as np
import pytest

from firmware_sim.faults import Fault
from rov_hil_app.jobs.simulate import SimOptions, run_simulation
from rov_hil.kinematics import wrap_angle
from rov_hil_app.report.metrics import position_error


def est_errors(ts):
    ep = np.sqrt((ts["x"] - ts["x_hat"]) ** 2 + (ts["y"] - ts["y_hat"]) ** 2 + (ts["z"] - ts["z_hat"]) ** 2)
    ey = np.abs(wrap_angle(ts["psi"] - ts["psi_hat"]))
    ev = np.sqrt(sum((ts[f"{c}_true"] - ts[f"{c}_hat"]) ** 2 for c in ("u", "v", "w")))
    return ep, ey, ev


def rms(x):
    return float(np.sqrt(np.mean(x ** 2)))


def test_circle_on_the_estimate_meets_control_and_estimation_bounds():
    res = run_simulation(SimOptions(scenario="circle", seed=5, estimator="ekf"))
    ts = res.timeseries.frame()
    t = ts["t"]
    assert position_error(ts)[t >= 10].max() <= 0.05
    assert rms(position_error(ts)[t >= 15]) <= 0.02
    ep, ey, ev = est_errors(ts)
    assert rms(ep) <= 0.005, f"RMS estimate position {rms(ep) * 1000:.2f} mm"
    assert math.degrees(rms(ey)) <= 0.3
    assert rms(ev) <= 0.02


def test_point_to_point_on_the_estimate():
    ts = run_simulation(SimOptions(scenario="point-to-point", seed=8, estimator="ekf")).timeseries.frame()
    t = ts["t"]
    d = np.sqrt((ts["x"] - 3.0) ** 2 + (ts["y"] - 2.5) ** 2 + (ts["z"] - 2.0) ** 2)
    assert d[t >= 10].max() <= 0.05
    assert math.degrees(np.abs(wrap_angle(ts["psi"] - 1.0))[t >= 10].max()) <= 1.0


def test_station_keeping_on_the_estimate():
    ts = run_simulation(SimOptions(scenario="station-keeping", seed=6, estimator="ekf", duration=40)).timeseries.frame()
    assert rms(position_error(ts)[ts["t"] >= 10]) <= 0.015


def test_arm_dropout_coasts_on_the_imu_and_reconverges():
    res = run_simulation(SimOptions(scenario="station-keeping", seed=1, estimator="ekf", duration=30,
                                    faults=(Fault("arm_dropout", 20.0, 2.0),)))
    ts = res.timeseries.frame()
    t = ts["t"]
    during = (t >= 20.0) & (t < 22.0)
    assert np.any(ts["health"][during] == 1)  # reported stale while the arm is gone
    assert np.all(ts["armed"][during] == 1)  # ... but still controlling (coasting on the IMU)
    assert position_error(ts)[t >= 20.0].max() <= 0.10
    ep, _, _ = est_errors(ts)
    before = rms(ep[(t >= 15) & (t < 20)])
    after = (t >= 24.0)  # within 2 s of the arm's return the error is back to its usual level
    assert ep[after].max() <= max(5 * before, 0.003)
    assert np.all(ts["health"][t >= 24.0] == 0)


def test_joint_glitch_is_rejected_and_does_not_move_the_vehicle():
    res = run_simulation(SimOptions(scenario="station-keeping", seed=2, estimator="ekf", duration=25,
                                    faults=(Fault("arm_glitch", 15.0, magnitude=math.radians(20.0), target=0),)))
    ts = res.timeseries.frame()
    t = ts["t"]
    before = np.array([ts[c][np.searchsorted(t, 14.9)] for c in ("x", "y", "z")])
    moved = max(np.linalg.norm(np.array([ts["x"][i], ts["y"][i], ts["z"][i]]) - before)
                for i in np.flatnonzero((t >= 15.0) & (t <= 20.0)))
    assert moved <= 0.01, f"moved {moved * 1000:.1f} mm after the glitch"
    rejected = res.core.estimator.counters
    assert sum(v for k, v in rejected.get("arm", {}).items() if "gate" in k or "reject" in k) >= 1, rejected
