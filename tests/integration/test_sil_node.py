"""The two nodes of the loop test in one process, on one Zenoh session (peer, loopback, no multicast).

* Malformed and stale payloads are counted and ignored *at node level*: injected on the sensor,
  truth and command keys every tick, they show up in the nodes' drop counts by reason while the
  control node's run stays bit-identical to a clean in-process lockstep run.
* The control node publishes ``state/estimate`` and ``control/status`` (with its loop timing)
  every tick; with an operator config it arms only on ``operator/request`` (the operator link's key).
* The simulated vehicle's real-time loop, on a fake clock: the ESC command timeout and the plant
  catch-up after a late tick, deterministically.
* Node configuration errors name the file, the key and the value.
"""

import math
import struct
import threading
import time

import numpy as np
import pytest

from firmware_sim.inprocess import create
from firmware_sim.node import EscWatchdog, SimulatorNode
from rov_hil.contract import keys
from rov_hil.contract.messages import (ArmJoints, ControlStatus, Estimate, ImuSample, OperatorRequest, SimTruth,
                                       ThrusterCommand)
from rov_hil.control.factory import make_controller
from rov_hil.supervisor import Failsafe, Mode, ModeMachine, load_operator_config
from rov_hil.control.reference import make_reference
from rov_hil.errors import ConfigError
from rov_hil.runtime.clock import WallClock
from rov_hil.estimation.truth import TruthEstimator
from rov_hil.runtime.core import ControlCore
from rov_hil.runtime.node import run_in_process
from rov_hil.runtime.mailbox import Channel, Mailbox
from rov_hil.runtime.node import ControlNode
from rov_hil.runtime.node_config import load_control_config, load_simulator_config
from rov_hil.runtime.timeseries import TimeseriesRecorder
from rov_hil.runtime.zenoh_hardware import SimulatorLink, ZenohHardware
from rov_hil.runtime.zenoh_session import ContractPublisher, ZenohSettings, open_session

V = "nodetest"
RATE = 200.0
DT = 1.0 / RATE
N = 200  # ticks: 1 s of simulated time


def make_core(vehicle):
    ctrl = make_controller("asmc", vehicle)
    return ControlCore(vehicle, ctrl, make_reference("circle", start=np.zeros(6)), TruthEstimator(stale_s=2.5 * DT))


class JunkLink:
    """The simulator's link, plus bad payloads on the imu, truth and command keys after each tick's inputs."""

    def __init__(self, link, session):
        self.link = link
        self.lockstep = link.lockstep
        self.commands = link.commands
        self.imu = ContractPublisher(session, keys.sensor_imu(V), ImuSample)
        self.truth = ContractPublisher(session, keys.sim_truth(V), SimTruth)
        self.cmd = ContractPublisher(session, keys.thrusters_cmd(V), ThrusterCommand)

    def publish_inputs(self, inputs):
        inputs_no_truth = type(inputs)(**{**inputs.__dict__, "truth": None})
        self.link.publish_inputs(inputs_no_truth)
        sent = self.link.publish(inputs.truth)
        t = inputs.truth.t_sample
        good = ImuSample(t_sample=t, gyro=np.zeros(3), accel=np.zeros(3)).encode()
        nan = bytearray(good)
        struct.pack_into("<d", nan, 22, math.nan)  # first gyro value (header is 22 bytes)
        for raw in (b"junk", bytes([7]) + good[1:], bytes(nan), ArmJoints(t_sample=t).encode()):
            self.imu.put_raw(raw)  # malformed, version, non_finite, wrong_type
        self.imu.put(ImuSample(t_sample=t - 1.0), t_publish=t)  # in order, but 1 s old at the tick: stale
        genuine = self.link.outbox.publisher(SimTruth)  # order is checked per publisher: the same one's
        genuine.put_raw(sent.encode())  # duplicate
        genuine.put_raw(type(sent)(**{**sent.__dict__, "seq": (sent.seq - 1) & 0xFFFFFFFF}).encode())  # out of order
        self.truth.put_raw(b"\x01\x29")  # malformed
        self.cmd.put_raw(b"\x01\x0a\x00")  # malformed, on the simulator's command key
        return 0

    def take_commands(self):
        return self.link.take_commands()

    def close(self):
        for p in (self.imu, self.truth, self.cmd):
            p.close()


def run_pair(vehicle, core, wrap_link, *, arm=True, rows=None, sim=None, ticks=N, operator=None):
    """Control node (in a thread) and simulated vehicle (here) in lockstep on one session, ``ticks`` ticks.

    ``wrap_link(link, session)`` may wrap the simulator's link; ``sim`` is the in-process simulator
    (default: seed 5 at the origin); ``operator`` the simulator's scripted operator. Returns the two
    reports and the estimates and statuses the control node published.
    """
    errors = []
    with open_session(ZenohSettings(gossip_scouting=False)) as session:
        hw = ZenohHardware(session, V, truth=True, lockstep_period=DT, lockstep_timeout=10.0)
        telemetry = Mailbox([Channel("estimate", keys.state_estimate(V), Estimate, depth=ticks + 8),
                             Channel("status", keys.control_status(V), ControlStatus, depth=ticks + 8)]).subscribe(session)
        node = ControlNode(core, hw, period=DT, vehicle_id=V, session=session, timeseries=rows,
                           arm_on_activate=arm, max_ticks=ticks, start_timeout=20.0)
        link = SimulatorLink(session, V, lockstep=True, lockstep_timeout=10.0, operator=operator is not None)
        wrapped = wrap_link(link, session)
        sim = SimulatorNode(create(vehicle, seed=5, eta0=np.zeros(6)) if sim is None else sim, wrapped,
                            vehicle_id=V, period=DT, start_timeout=20.0, lockstep_timeout=10.0, operator=operator)

        def control():
            try:
                node.run(hw.clock)
            except BaseException as exc:  # noqa: BLE001 - re-raised in the test thread
                errors.append(exc)

        thread = threading.Thread(target=control, name="control-node")
        try:
            node.configure()
            node.activate()
            thread.start()
            with sim:
                sim_report = sim.run_lockstep(ticks)
        finally:
            node.request_stop()  # returns at once if it has already run its N ticks
            if thread.ident is not None:
                thread.join(30.0)
            assert not thread.is_alive()
            node.shutdown()
            deadline = time.monotonic() + 5.0  # the last telemetry may still be on its way
            while telemetry.pending("status") < node.stats.ticks and time.monotonic() < deadline:
                time.sleep(0.01)
            if wrapped is not link:
                wrapped.close()
            link.close()
            telemetry.close()
        if errors:
            raise errors[0]
        return node.finish_report(), sim_report, telemetry.take_channel("estimate"), telemetry.take_channel("status")


def test_bad_payloads_are_counted_and_ignored_by_both_nodes(vehicle):
    reference = TimeseriesRecorder(N, 8)
    clean_core = make_core(vehicle)
    reference.set_adaptive(True)
    run_in_process(clean_core, create(vehicle, seed=5, eta0=np.zeros(6)), RATE, (N - 1) * DT, timeseries=reference)

    core = make_core(vehicle)
    rows = TimeseriesRecorder(N, 8)
    rows.set_adaptive(True)
    report, sim_report, estimates, statuses = run_pair(vehicle, core, JunkLink, rows=rows)

    assert report.stop_reason == "ticks" and report.ticks == N and sim_report.ticks == N
    # every bad payload counted once, by reason, per tick; nothing else dropped
    assert report.dropped_inputs == {
        "imu": {"malformed": N, "version": N, "non_finite": N, "wrong_type": N, "stale": N},
        "truth": {"duplicate": N, "out_of_order": N, "malformed": N},
    }
    assert core.counters.dropped_inputs == {"malformed": 2 * N, "version": N, "non_finite": N, "wrong_type": N,
                                            "stale": N, "duplicate": N, "out_of_order": N}
    assert sim_report.dropped_commands == {"command": {"malformed": N}} and sim_report.late_commands == 0
    # ... and ignored: the run is the clean in-process run, bit for bit
    a, b = reference.frame(), rows.frame()
    for c in a:
        assert np.array_equal(a[c], b[c], equal_nan=True), c
    # telemetry every tick, with the loop's timing in control/status
    assert [e.t_sample for e in estimates] == [k * DT for k in range(N)]
    assert [s.ticks for s in statuses] == list(range(1, N + 1))
    assert all(s.compute > 0.0 and s.lateness == 0.0 for s in statuses)
    assert all(s.period == pytest.approx(DT) for s in statuses[1:]) and statuses[-1].armed == 1


class OperatorLink:
    """The simulator's link, plus what an operator link would publish: POSHOLD, then ARM at tick 20."""

    def __init__(self, link, session):
        self.link, self.lockstep, self.commands = link, link.lockstep, link.commands
        self.requests = ContractPublisher(session, keys.operator_request(V), OperatorRequest)
        self.k = 0

    def publish_inputs(self, inputs):
        self.link.publish_inputs(inputs)
        if self.k == 20:
            t = inputs.truth.t_sample
            for kind, mode in ((OperatorRequest.SET_MODE, 16), (OperatorRequest.ARM, 0)):
                self.requests.put(OperatorRequest(t_sample=t, kind=kind, mode=mode, source=255), t_publish=t)
        self.k += 1

    def take_commands(self):
        return self.link.take_commands()

    def close(self):
        self.requests.close()


def test_operator_requests_reach_the_mode_machine_over_zenoh(vehicle):
    """With an operator config the node never arms by itself; requests on operator/request arm it."""
    modes = ModeMachine.from_config(load_operator_config("default"))
    core = ControlCore(vehicle, make_controller("asmc", vehicle), make_reference("station-keeping", start=np.zeros(6)),
                       TruthEstimator(stale_s=2.5 * DT), modes=modes)
    report, _, _, statuses = run_pair(vehicle, core, OperatorLink, arm=False)
    assert report.ticks == N and report.dropped_inputs == {}
    armed = np.array([s.armed for s in statuses])
    modes = np.array([s.mode for s in statuses])
    assert not armed[:20].any() and (modes[:20] == 19).all()  # boots disarmed in MANUAL
    assert armed[20:].all() and (modes[20:] == 16).all()  # POSHOLD and armed from the tick they arrived


def test_a_leak_reaches_the_mode_machine_over_zenoh(vehicle):
    """The simulated vehicle's leak detector on ``sensor/leak``: dry at 5 Hz, then its first wet reading
    puts the armed vehicle in SURFACE on the tick it arrives, latched, still armed."""
    sim_vehicle = create(vehicle, seed=5, eta0=np.zeros(6))

    class WetAtHalfASecond(OperatorLink):
        def publish_inputs(self, inputs):
            super().publish_inputs(inputs)
            if self.k == 101:  # tick 100 (t = 0.5 s) published: the next reading, 0.6 s, is wet
                sim_vehicle.set_leak(True)

    modes = ModeMachine.from_config(load_operator_config("default"))
    core = ControlCore(vehicle, make_controller("asmc", vehicle), make_reference("station-keeping", start=np.zeros(6)),
                       TruthEstimator(stale_s=2.5 * DT), modes=modes)
    report, _, _, statuses = run_pair(vehicle, core, WetAtHalfASecond, arm=False, sim=sim_vehicle)
    assert report.ticks == N and report.dropped_inputs == {}
    leak = np.array([bool(s.failsafe & Failsafe.LEAK) for s in statuses])
    modes = np.array([s.mode for s in statuses])
    assert not leak[:120].any() and leak[120:].all()  # the 0.6 s reading, taken on tick 120
    assert (modes[20:120] == Mode.POSHOLD).all() and (modes[120:] == Mode.SURFACE).all()
    assert all(s.armed for s in statuses[20:])


def test_esc_watchdog_applies_the_newest_command_until_its_timeout():
    esc = EscWatchdog(0.1)
    assert not esc.command(0.0).armed  # nothing received yet: neutral, and no stop event
    cmd = ThrusterCommand(t_sample=0.0, armed=1, normalized=np.full(8, 0.3), force=np.zeros(8))
    esc.receive(cmd, 0.01)
    assert esc.command(0.05) is cmd and esc.command(0.01 + 0.0999) is cmd
    off = esc.command(0.11)
    assert not off.armed and not off.normalized.any()
    assert esc.stops == [(0.01, 0.11)]
    esc.receive(cmd, 0.2)
    assert esc.command(0.2) is cmd and esc.stops == [(0.01, 0.11)]
    with pytest.raises(ValueError, match="timeout"):
        EscWatchdog(0.0)


class FakeTime:
    """Monotonic nanoseconds that only move when the loop sleeps or the test says so."""

    def __init__(self, ns=10_000_000_000):
        self.ns = ns
        self.stall_at: dict[int, int] = {}  # tick index → extra ns the simulator is late by

    def now_ns(self):
        return self.ns

    def sleep(self, s):
        self.ns += max(1, int(round(s * 1e9)))


class ScriptedLink:
    """Commands for ticks < ``last_command_tick`` (one per tick), published payloads counted."""

    lockstep = None
    commands = None

    def __init__(self, last_command_tick):
        self.last = last_command_tick
        self.published = 0
        self.tick = 0

    def publish_inputs(self, inputs):
        self.published += 1

    def take_commands(self):
        k, self.tick = self.tick, self.tick + 1
        if k >= self.last:
            return []
        return [ThrusterCommand(seq=k, t_sample=k * DT, t_publish=k * DT, armed=1, normalized=np.full(8, 0.5),
                                force=np.zeros(8))]


def test_simulator_wall_loop_stops_escs_on_timeout_and_catches_up_late_ticks(vehicle):
    ft = FakeTime()
    clock = WallClock(DT, epoch_ns=ft.ns, now_ns=ft.now_ns, sleep=ft.sleep)
    clock.start(at_ns=ft.ns)
    sim = create(vehicle, seed=1, eta0=np.zeros(6))
    link = ScriptedLink(last_command_tick=40)
    node = SimulatorNode(sim, link, vehicle_id=V, period=DT, esc_timeout=0.1, trace_rows=200)
    real_write = sim.write
    writes = []

    def write(t, dt, cmd):
        writes.append(t)
        real_write(t, dt, cmd)
        if len(writes) == 60:
            ft.ns += int(3.5 * DT * 1e9)  # the simulator is late: deadlines 60..62 pass; 62 runs late

    sim.write = write
    with node:
        report = node.run_wall(clock, 100)
    tr = node.trace.frame()
    assert report.ticks == 100 - 2 and report.catchup_steps == 2 and report.time_jumps == 0  # 60, 61 skipped
    assert np.allclose(writes, np.arange(100) * DT)  # every period integrated once, in order
    # commands until tick 39 (t = 0.195 s), received at their tick: ESCs stop at 0.195 + 0.1 s
    assert report.esc_stops == [(pytest.approx(39 * DT), pytest.approx(59 * DT))]
    on = tr["esc_on"] == 1.0
    assert on[tr["t"] < 59 * DT - 1e-9].all() and not on[tr["t"] >= 59 * DT - 1e-9].any()
    assert np.all(tr["out1"][tr["t"] >= 59 * DT - 1e-9] == 0.0) and np.all(tr["out1"][on] == 0.5)
    assert report.commands_received == 40 and link.published == report.ticks


def test_control_node_lifecycle_is_enforced(vehicle):
    with open_session(ZenohSettings(gossip_scouting=False)) as session:
        node = ControlNode(make_core(vehicle), ZenohHardware(session, V), period=DT, vehicle_id=V)
        with pytest.raises(RuntimeError, match="state unconfigured"):
            node.run(WallClock(DT))
        with pytest.raises(RuntimeError, match="activate"):
            node.activate()
        node.configure()
        node.shutdown()
        node.shutdown()  # idempotent
        assert node.state == "finalized"


def test_node_config_errors_name_the_key(tmp_path):
    f = tmp_path / "n.toml"
    f.write_text('[node]\nvehicle_id = "rov1"\n[clock]\nmode = "fast"\n')
    with pytest.raises(ConfigError, match=r"clock.mode = 'fast'"):
        load_control_config(f)
    f.write_text("[zenoh]\nmulticast_scouting = true\n")
    with pytest.raises(ConfigError, match="multicast scouting stays off"):
        load_simulator_config(f)
    f.write_text("[sim]\nesc_timeout = 0.1\n")
    with pytest.raises(ConfigError, match=r"\[sim\]: unknown key 'esc_timeout' \(did you mean 'esc_timeout_s'\?\)"):
        load_simulator_config(f)
    f.write_text('[clock]\nmode = "wall"\ntrigger = "imu"\n')
    with pytest.raises(ConfigError, match="control-node setting"):
        load_simulator_config(f)
    f.write_text('[node]\nvehicle_id = "rov/1"\n')
    with pytest.raises(ConfigError, match="rov/1"):
        load_control_config(f)
    with pytest.raises(ConfigError, match="does not exist"):
        load_control_config(tmp_path / "missing.toml")


def test_the_reference_form_is_read_from_the_control_section_and_checked(tmp_path, vehicle):
    from rov_hil_app.jobs.run import build_core

    f = tmp_path / "n.toml"
    f.write_text('[control]\nscenario = "point-to-point"\nestimator = "truth"\n')
    assert load_control_config(f).reference == "shaped"
    f.write_text('[control]\nscenario = "point-to-point"\nreference = "paper"\nestimator = "truth"\n')
    cfg = load_control_config(f)
    assert cfg.reference == "paper"
    core = build_core(cfg, vehicle, 200.0, wall=False)
    np.testing.assert_array_equal(core.reference.sample(0.0).eta, [3.0, 2.5, 2.0, 0.0, 0.0, 1.0])  # the step
    f.write_text('[control]\nreference = "step"\n')
    with pytest.raises(ConfigError, match=r"control.reference = 'step' must be one of shaped, paper"):
        load_control_config(f)


def test_clock_trigger_and_process_cpus_are_read_and_checked(tmp_path):
    from rov_hil.config import load_vehicle
    from rov_hil_app.jobs.run import _trigger_settings

    f = tmp_path / "n.toml"
    f.write_text('[clock]\nmode = "wall"\ntrigger = "imu"\n[runtime]\nprocess_cpus = [1]\n')
    cfg = load_control_config(f)
    assert cfg.clock.trigger == "imu" and cfg.clock.trigger_timeout_s == 0.0015 and cfg.runtime.process_cpus == (1,)
    assert cfg.recorder_on_error == "continue"  # a failed flight log never stops the loop by default
    s = _trigger_settings(cfg, load_vehicle("bluerov2_heavy"), DT)
    assert (s.channel, s.window, s.timeout) == ("imu", pytest.approx(0.001 + 1 / 400.0), 0.0015)  # [sensors.imu]
    f.write_text('[clock]\nmode = "wall"\ntrigger = "truth"\ntrigger_window_s = 0.002\n')
    s = _trigger_settings(load_control_config(f), load_vehicle("bluerov2_heavy"), DT)
    assert (s.channel, s.window) == ("truth", 0.002)
    f.write_text('[clock]\nmode = "wall"\n')
    assert _trigger_settings(load_control_config(f), load_vehicle("bluerov2_heavy"), DT) is None
    f.write_text('[clock]\nmode = "wall"\ntrigger = "imu"\ntrigger_timeout_s = 0.005\n')
    with pytest.raises(ConfigError, match="shorter than the period"):
        _trigger_settings(load_control_config(f), load_vehicle("bluerov2_heavy"), DT)
    from rov_hil_app.jobs.run import _check_clock

    f.write_text('[clock]\nmode = "wall"\nspin_s = 0.0003\n')
    _check_clock(load_control_config(f), 0.005)  # 6 % of the period
    with pytest.raises(ConfigError, match=r"n\.toml: \[clock\] spin_s 0\.3 ms is 30\.0 %"):
        _check_clock(load_control_config(f), 0.001)
    f.write_text('[clock]\nspin_s = 0.0003\n')
    _check_clock(load_control_config(f), 0.001)  # lockstep never spins
    for text, match in (('[clock]\ntrigger = "imu"\n', "needs mode = 'wall'"),
                        ('[clock]\nmode = "wall"\ntrigger = "gps"\n', "clock.trigger = 'gps'"),
                        ('[clock]\nmode = "wall"\ntrigger = "imu"\ntrigger_timeout_s = 0.0\n', "trigger_timeout_s"),
                        ("[runtime]\nprocess_cpus = 1\n", "process_cpus"),
                        ("[runtime]\nprocess_cpus = [-1]\n", "process_cpus"),
                        ("[runtime]\nprocess_fifo_priority = 0\n", "process_fifo_priority"),
                        ("[runtime]\nrecorder_fifo_priority = true\n", "recorder_fifo_priority"),
                        ("[runtime]\nrecorder_fifo_priority = 50\n[runtime.realtime]\nfifo_priority = 50\n",
                         "must be below"),
                        ('[recorder]\non_error = "halt"\n', "recorder.on_error = 'halt'")):
        f.write_text(text)
        with pytest.raises(ConfigError, match=match):
            load_control_config(f)


def test_loop_test_asks_for_three_fifo_levels_and_locked_memory(tmp_path):
    """Zenoh's I/O above the loop, the flight recorder below it, in both processes' configs."""
    from rov_hil_app.jobs.sil import SilLauncher, SilOptions
    from rov_hil.runtime.node_config import load_simulator_config

    run = SilLauncher(SilOptions(realtime=True), tmp_path)
    run.write_configs()
    ctl, sim = load_control_config(run.paths.control_config), load_simulator_config(run.paths.sim_config)
    assert (ctl.runtime.process_fifo_priority, ctl.runtime.realtime.fifo_priority, ctl.runtime.recorder_fifo_priority,
            ctl.runtime.realtime.lock_memory, ctl.runtime.gil_switch_interval_s) == (55, 50, 40, True, 0.0005)
    assert (sim.runtime.process_fifo_priority, sim.runtime.realtime.fifo_priority) == (55, 50)
    run = SilLauncher(SilOptions(realtime=True, fifo_priority=None), tmp_path / "normal")
    run.paths.out.mkdir()
    run.write_configs()
    ctl = load_control_config(run.paths.control_config)
    assert ctl.runtime.process_fifo_priority is None and not ctl.runtime.realtime.requested
    run = SilLauncher(SilOptions(), tmp_path / "lockstep")  # lockstep: no deadlines, normal scheduling
    run.paths.out.mkdir()
    run.write_configs()
    ctl = load_control_config(run.paths.control_config)
    assert ctl.runtime.process_fifo_priority is None and not ctl.runtime.realtime.requested


def test_loop_test_spins_at_most_a_tenth_of_the_period_by_default(tmp_path, capsys):
    """0.3 ms at 200 Hz, 0.1 ms at 1 kHz, in both processes; a given spin is kept, and one longer
    than the clocks accept is refused before any process starts."""
    from rov_hil.runtime.node_config import load_simulator_config
    from rov_hil_app.cli import main
    from rov_hil_app.jobs.sil import SilLauncher, SilOptions

    for rate, spin, expected in ((None, None, 0.0003), (1000.0, None, 0.0001), (1000.0, 0.00015, 0.00015)):
        run = SilLauncher(SilOptions(realtime=True, rate_hz=rate, spin=spin), tmp_path / f"{rate}-{spin}")
        run.paths.out.mkdir()
        run.write_configs()
        ctl, sim = load_control_config(run.paths.control_config), load_simulator_config(run.paths.sim_config)
        assert ctl.clock.spin_s == pytest.approx(expected, abs=1e-12) and sim.clock.spin_s == ctl.clock.spin_s
    out = tmp_path / "refused"
    assert main(["sil", "--realtime", "--rate", "1000", "--spin", "0.0003", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "--spin 0.3 ms is 30.0 % of the 1 ms period" in err and not out.exists()


@pytest.mark.parametrize("command, table", [("run", "control"), ("firmware-sim", "sim")])
def test_a_node_refuses_a_spin_too_long_for_its_period_before_it_starts(command, table, tmp_path, capsys):
    from rov_hil_app.cli import main

    f = tmp_path / "node.toml"
    f.write_text(f'[clock]\nmode = "wall"\nspin_s = 0.0003\n[{table}]\nrate_hz = 1000\n')
    assert main([command, "--config", str(f)]) == 2
    assert "node.toml: [clock] spin_s 0.3 ms is 30.0 % of the 1 ms period" in capsys.readouterr().err


def test_the_loop_tests_summary_prints_the_real_time_budget_beside_the_settings():
    from rov_hil_app.jobs.sil import realtime_lines

    budget = {"runtime_us": 950000, "period_us": 1000000, "share": 0.95}
    s = {"process_settings": {"control": {"applied": ["SCHED_FIFO 55"], "refused": [], "rt_budget": budget},
                              "firmware_sim": {"applied": [],
                                               "refused": ["SCHED_FIFO 55: EPERM: Operation not permitted"]}},
         "realtime_settings": {"control": {"applied": ["SCHED_FIFO 50"], "refused": []}, "firmware_sim": None},
         "recorder_settings": None}
    lines = realtime_lines(s)
    assert lines[0] == ("  real-time settings control: SCHED_FIFO 55, SCHED_FIFO 50 "
                        "(kernel real-time budget 95 % of every 1 s)")
    assert lines[1].startswith("  WARNING real-time settings NOT granted") and "firmware_sim: SCHED_FIFO 55" in lines[1]
    assert len(lines) == 2  # nothing granted to the simulator: no line of its settings


def test_loop_test_on_the_can_bus_writes_the_simulated_sensors_node_ids(tmp_path):
    """The driver's bus file names the simulated sensor nodes; a --bus-config naming none, or
    others, is refused before any process starts (the driver would drop every sensor frame)."""
    import re
    import tomllib

    from drivers.can.config import CanBusConfig
    from firmware_sim.bus.can_vehicle import SENSOR_NODE_IDS
    from rov_hil.config import config_root
    from rov_hil.errors import ConfigError
    from rov_hil_app.jobs.sil import SilLauncher, SilOptions

    run = SilLauncher(SilOptions(bus="can"), tmp_path / "ok")
    run.paths.out.mkdir(parents=True)
    run.write_configs()
    bus = tomllib.loads(run.paths.control_config.read_text())["bus"]
    cfg = CanBusConfig.from_table(bus)
    assert {k: getattr(cfg, k) for k in SENSOR_NODE_IDS} == SENSOR_NODE_IDS
    base = config_root().joinpath("buses", "sim_slcan_pty.toml").read_text()
    for name, edited, words in (
            ("none", re.sub(r"(?m)^node_id = 31 .*$", "", base), r"bus\.can\.imu\.node_id: missing"),
            ("other", re.sub(r"(?m)^node_id = 32 ", "node_id = 42 ", base),
             r"bus\.can\.depth\.node_id = 42, but the simulated depth node is 32")):
        f = tmp_path / f"{name}.toml"
        f.write_text(edited)
        run = SilLauncher(SilOptions(bus="can", bus_config=str(f)), tmp_path / name)
        run.paths.out.mkdir(parents=True)
        with pytest.raises(ConfigError, match=words):
            run.write_configs()


def test_loop_test_gives_each_process_its_own_cpu(monkeypatch):
    import os

    from rov_hil_app.jobs import sil

    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1, 2, 3})
    assert sil.process_cpus(True) == ([3], [2]) and sil.process_cpus(False) == ([], [])
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {5})
    assert sil.process_cpus(True) == ([], [])  # one CPU: nothing to separate


def test_simulator_publishes_the_imu_last(vehicle):
    """A control node triggered by the IMU sample finds the period's other samples already there."""
    sim = create(vehicle, sensors="default")
    sim.configure()
    sim.activate()
    cmd = ThrusterCommand(t_sample=0.0, armed=0)
    for k in range(3):
        sim.write(k * DT, DT, cmd)
    inputs = sim.read(3 * DT, DT)
    assert inputs.imu and inputs.truth is not None

    order = []

    class Recording(SimulatorLink):
        def __init__(self):  # no session: only the ordering of publish_inputs is under test
            pass

        def publish(self, payload):
            order.append(type(payload).__name__)

    n = Recording().publish_inputs(inputs)
    assert n == len(order) and order[-len(inputs.imu):] == ["ImuSample"] * len(inputs.imu)
    assert order.index("SimTruth") < order.index("ImuSample")


class _DiskFillsAt:
    """``os.pwrite`` of the flight log's file that takes ``limit`` bytes and then fails as a full disk
    does (ENOSPC)."""

    def __init__(self, limit):
        import os

        self.limit = limit
        self.written = 0
        self._pwrite = os.pwrite

    def __call__(self, fd, data, offset):
        import errno

        if self.written + len(data) > self.limit:
            raise OSError(errno.ENOSPC, "No space left on device")
        self.written += len(data)
        return self._pwrite(fd, data, offset)


class _QuietHardware:
    """No sensors: the core commands neutral; enough to exercise the loop's bookkeeping."""

    def __init__(self):
        self.written = []

    def configure(self):
        pass

    def activate(self):
        pass

    def read(self, t, dt):
        from rov_hil.runtime.inputs import Inputs

        return Inputs()

    def write(self, t, dt, command):
        self.written.append(command)

    def deactivate(self):
        pass

    def shutdown(self):
        pass


@pytest.mark.parametrize("policy", ["continue", "stop"])
def test_flight_log_on_a_full_disk_keeps_the_loop_or_stops_it_as_configured(vehicle, tmp_path, monkeypatch,
                                                                               policy):
    from rov_hil.runtime import valid_mcap
    from rov_hil.runtime.recorder import FlightRecorder, RecorderError, read_log

    path = tmp_path / "flight.mcap"
    monkeypatch.setattr(valid_mcap.os, "pwrite", _DiskFillsAt(40_000))
    rec = FlightRecorder(path, flush_period=0.05)
    hw = _QuietHardware()
    node = ControlNode(make_core(vehicle), hw, period=DT, vehicle_id=V, recorder=rec, recorder_on_error=policy,
                       max_ticks=200)
    node.configure()
    node.activate()
    if policy == "stop":
        with pytest.raises(RecorderError, match="No space left"):
            node.run(WallClock(DT))
        with pytest.raises(RecorderError):
            node.shutdown()
        assert len(hw.written) < 200  # the loop stopped; the simulated ESCs would time out
        return
    report = node.run(WallClock(DT))
    node.shutdown()  # does not raise: the failure is in the report
    report = node.finish_report()
    r = report.recorder
    assert report.stop_reason == "ticks" and report.ticks + report.loop["skipped"] == 200
    assert len(hw.written) >= report.ticks  # every tick commanded (plus the neutral one on deactivate)
    assert "No space left" in r["error"] and 0.0 <= r["failed_at_s"] and r["ticks_not_recorded"] > 0
    assert r["written"] + r["ticks_not_recorded"] <= report.ticks
    monkeypatch.undo()  # the real os.pwrite again
    log = read_log(path)  # what reached the disk before it filled is readable
    assert not log.complete and 0 < len(log.topic("/control/status")) <= r["written"]
