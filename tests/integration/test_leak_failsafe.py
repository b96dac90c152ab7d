"""The leak failsafe in the closed loop: the simulated vehicle's detector gets wet, the vehicle surfaces.

The real core (the default operator config: FS_LEAK_ENABLE = 2, surface) holds depth in POSHOLD;
``set_leak(True)`` on the in-process simulator wets its detector, whose next reading (5 Hz) must put
the vehicle in SURFACE, armed, ascending. Lockstep and seeded, so the detection time is exact: one
detector period at most. The default test flies on the true state (the detector is the hull's, there
without the other sensors: a cheap run); the slow one on the EKF and the simulated sensors, up to
the surface.
"""

import numpy as np
import pytest

from rov_hil.contract.messages import OperatorInput, OperatorRequest
from rov_hil.runtime.assembly import CoreSpec, build_core
from rov_hil.runtime.node import run_in_process
from rov_hil.supervisor import Failsafe, Mode
from rov_hil_app.hardware import load_backend

GCS = 255
DEPTH = 2.0  # [m] NED z the vehicle holds before the leak


class GcsAtTheLink:
    """The simulated vehicle plus what the operator link hands the core: a GCS heartbeat and centred
    sticks every tick, and the pilot's requests on the ticks given."""

    def __init__(self, sim, requests: dict):
        self.sim, self.requests, self.k = sim, requests, 0

    def configure(self):
        self.sim.configure()

    def activate(self):
        self.sim.activate()

    def deactivate(self):
        self.sim.deactivate()

    def shutdown(self):
        self.sim.shutdown()

    def read(self, t, dt):
        inputs = self.sim.read(t, dt)
        inputs.gcs_heartbeat_t = t
        inputs.operator_input = [OperatorInput(t_sample=t, axes=np.zeros(4), source=GCS)]
        inputs.operator_requests = list(self.requests.get(self.k, ()))
        self.k += 1
        return inputs

    def write(self, t, dt, command):
        self.sim.write(t, dt, command)


def fly_into_a_leak(vehicle, duration, estimator, t_leak=1.0, seed=4):
    eta0 = np.array([0.0, 0.0, DEPTH, 0.0, 0.0, 0.0])
    core = build_core(CoreSpec(scenario="station-keeping", estimator=estimator, operator="default"), vehicle, eta0)
    sim = load_backend("inprocess")(vehicle, conditions="paper", seed=seed, eta0=eta0,
                                    sensors=None if estimator == "truth" else "default")
    hw = GcsAtTheLink(sim, {10: [OperatorRequest(seq=1, kind=OperatorRequest.SET_MODE, mode=int(Mode.POSHOLD),
                                                 source=GCS)],
                            11: [OperatorRequest(seq=2, kind=OperatorRequest.ARM, source=GCS)]})
    k_leak = int(round(t_leak * vehicle.control_rate_hz))
    rows = []

    def on_tick(k, t, inputs, out):
        rows.append((t, out.status.mode, out.status.armed, out.command.armed, out.status.failsafe,
                     float(sim.plant.eta[2]), out.events, [m.wet for m in inputs.leak]))
        if k == k_leak:
            sim.set_leak(True)  # after this tick's update: the detector's next reading is wet

    run_in_process(core, hw, vehicle.control_rate_hz, duration, on_tick=on_tick, arm=False)
    return rows, k_leak / vehicle.control_rate_hz


def check_leak_run(rows, t_leak, period):
    t = np.array([r[0] for r in rows])
    leak_bit = np.array([bool(r[4] & Failsafe.LEAK) for r in rows])
    z = np.array([r[5] for r in rows])
    armed = [r for r in rows if r[0] >= 0.06]
    assert all(r[2] and r[3] for r in armed), "armed from the request on, never disarmed by the leak"
    before = t <= t_leak
    assert all(r[1] == Mode.POSHOLD and r[4] == 0 for r in rows if 0.06 <= r[0] <= t_leak)
    assert np.max(np.abs(z[before & (t >= 0.06)] - DEPTH)) < 0.05  # the buoyant vehicle settles in the hold
    assert not any(any(w) for r in rows if r[0] <= t_leak for w in [r[7]])  # dry readings until the leak
    k_det = int(np.argmax(leak_bit))
    assert leak_bit[k_det] and np.all(leak_bit[k_det:]), "the leak latches"
    detection = t[k_det] - t_leak
    assert 0.0 < detection <= period + 1e-9, f"detected {detection:.3f} s after the leak"
    assert True in rows[k_det][7]  # on the first wet reading
    assert "failsafe leak: surface (probe 0 wet)" in rows[k_det][6]
    assert "mode POSHOLD -> SURFACE (failsafe leak)" in rows[k_det][6]
    assert all(r[1] == Mode.SURFACE for r in rows[k_det:])
    return detection, t[k_det], t, z


def test_a_leak_surfaces_the_vehicle_within_one_detector_period(vehicle):
    rows, t_leak = fly_into_a_leak(vehicle, duration=3.5, estimator="truth")
    detection, t_det, t, z = check_leak_run(rows, t_leak, period=0.2)  # [sensors.leak] rate_hz = 5
    after = t >= t_det + 1.0
    rate = -np.diff(z[after]) * vehicle.control_rate_hz
    assert z[-1] < DEPTH - 0.35, f"ascended only {DEPTH - z[-1]:.3f} m in {t[-1] - t_det:.1f} s"
    assert 0.15 <= float(np.mean(rate)) <= 0.22, f"mean ascent rate {np.mean(rate):.3f} m/s (SURFACE_RATE 0.2)"
    print(f"leak at {t_leak:.3f} s, SURFACE at {t_det:.3f} s: detected after {detection * 1000:.0f} ms; "
          f"ascent {np.mean(rate):.3f} m/s")


@pytest.mark.slow
def test_a_leak_brings_the_vehicle_to_the_surface(vehicle):
    rows, t_leak = fly_into_a_leak(vehicle, duration=16.0, estimator="ekf")
    check_leak_run(rows, t_leak, period=0.2)
    z = np.array([r[5] for r in rows])
    assert any("surfaced" in e for r in rows for e in r[6])
    assert abs(z[-1]) < 0.05 and all(r[2] and r[1] == Mode.SURFACE for r in rows[-200:])
