"""MAVSDK flies the simulated vehicle with its defaults (system id 245, ground-station component).

``mavsdk`` 4 is MAVSDK's native binding: the MAVSDK library runs inside this process (no
``mavsdk_server`` child, no gRPC port) and speaks MAVLink over loopback UDP to the operator link
of :class:`~rov_hil_app.jobs.operator.RealtimeGcsRun`, the loop the MAVProxy tests fly
(``test_gcs_closed_loop``). Both ways of connecting are flown: the link sends to where MAVSDK
listens (``udpout`` → ``udpin://``), and MAVSDK sends to where the link listens (``udpin`` ←
``udpout://``). Checks read the simulated plant's true pose.
"""

from __future__ import annotations

import asyncio
import math

import pytest

from mavlink_gcs import HOST, free_udp_port
from rov_hil.supervisor import Action
from rov_hil_app.jobs.operator import RealtimeGcsRun
from test_gcs_closed_loop import ARMED, ETA, MANUAL, MODE, check_disarm_on_next_tick, latest, operator_config

mavsdk = pytest.importorskip("mavsdk.asyncio", reason="MAVSDK (pip install 'rov_hil[test]') is not installed")
from mavsdk.asyncio.plugins.action import ActionAsync, ActionError  # noqa: E402
from mavsdk.asyncio.plugins.manual_control import ManualControlAsync  # noqa: E402
from mavsdk.asyncio.plugins.param import ParamAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync  # noqa: E402

ORIGIN = (43.0, 5.0)  # [deg] config/operator/default.toml
BOUND_S = 40.0  # [s] the whole exchange with MAVSDK, at most


async def _wait(pred, timeout, period=0.02):
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout
    while loop.time() < end:
        if pred():
            return True
        await asyncio.sleep(period)
    return pred()


async def _first(gen, timeout=3.0):
    """The next item of a MAVSDK subscription, within ``timeout`` s."""
    async def take():
        async for item in gen:
            return item
    return await asyncio.wait_for(take(), timeout)


async def _sticks(mc, x, seconds, rate=20.0):
    """MANUAL_CONTROL through MAVSDK's plugin (x forward, z 0.5 = neutral throttle) for ``seconds``."""
    for _ in range(int(seconds * rate)):
        await mc.set_manual_control_input(x, 0.0, 0.5, 0.0)
        await asyncio.sleep(1.0 / rate)


async def _connect(url):
    cfg = mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION)
    assert cfg.system_id == 245  # MAVSDK's default, on the default allow-list
    sdk = mavsdk.Mavsdk(cfg)
    await sdk.add_any_connection(url)
    system = await sdk.first_autopilot(timeout_s=10.0)
    assert system is not None, f"MAVSDK found no autopilot on {url}"
    return sdk, system


async def _fly(run, url, report):
    sdk, system = await _connect(url)
    try:
        tel, par, act, mc = TelemetryAsync(system), ParamAsync(system), ActionAsync(system), ManualControlAsync(system)
        params = await par.get_all_params()
        ints = {p.name: p.value for p in params.int_params}
        floats = {p.name: p.value for p in params.float_params}
        report["params"] = (len(ints), len(floats))
        assert ints["FS_GCS_ENABLE"] == int(Action.POSHOLD) and ints["SYSID_MYGCS"] == 255
        assert floats["FS_GCS_TIMEOUT"] == pytest.approx(5.0)
        await par.set_param_int("FS_PILOT_INPUT", int(Action.WARN))  # typed integer write and read
        assert await par.get_param_int("FS_PILOT_INPUT") == int(Action.WARN)
        assert run.session.core.modes.failsafe.pilot_input.action == Action.WARN  # the live machine has it

        pos = await _first(tel.subscribe_position())
        assert abs(pos.latitude_deg - ORIGIN[0]) < 1e-3 and abs(pos.longitude_deg - ORIGIN[1]) < 1e-3
        home = await _first(tel.subscribe_home())
        assert (home.latitude_deg, home.longitude_deg) == pytest.approx(ORIGIN)
        att = await _first(tel.subscribe_attitude_euler())
        yaw_true = math.degrees(latest(run, ETA)[5])
        assert abs((att.yaw_deg - yaw_true + 180.0) % 360.0 - 180.0) < 5.0, (att.yaw_deg, yaw_true)
        health_ok = await _wait_async(lambda: tel.health(), lambda h: h.is_armable, 3.0)
        assert health_ok, "MAVSDK never saw the pre-arm check pass"

        await _sticks(mc, 0.0, 0.5)  # centred sticks first: arming needs them
        await act.arm()
        assert await _wait(lambda: latest(run, ARMED) == 1 and latest(run, MODE) == MANUAL, 2.0)
        assert await _first(tel.subscribe_armed()) is True
        x0 = latest(run, ETA)[0]
        forward = asyncio.create_task(_sticks(mc, 0.5, 3.0))  # half forward, still pushing at the disarm
        await asyncio.sleep(2.0)
        report["dx"] = dx = latest(run, ETA)[0] - x0
        assert dx > 0.2, f"moved {dx:.3f} m forward in 2 s"
        await act.disarm()
        assert await _wait(lambda: latest(run, ARMED) == 0, 2.0)
        await forward
    finally:
        sdk.destroy()


async def _wait_async(get, pred, timeout):
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout
    while loop.time() < end:
        if pred(await get()):
            return True
        await asyncio.sleep(0.1)
    return False


@pytest.mark.parametrize("vehicle_listens", [False, True], ids=["link-udpout", "link-udpin"])
def test_mavsdk_defaults_connect_list_set_arm_fly_manual_and_disarm(vehicle, vehicle_listens, tmp_path):
    # the failsafe parameters are read-only while signing is off (MAVSDK does not sign): a link the
    # test trusts lets them be set, so the typed integer write can be checked on one
    config = operator_config(tmp_path, ('failsafe_parameters_read_only = "auto"', "failsafe_parameters_read_only = false"))
    port = free_udp_port()
    if vehicle_listens:  # the link listens; MAVSDK sends to it and is answered where it sent from
        link_url, sdk_url = f"udpin:{HOST}:{port}", f"udpout://{HOST}:{port}"
    else:  # MAVSDK listens, as on its default udpin://:14540; the link sends there
        link_url, sdk_url = f"udpout:{HOST}:{port}", f"udpin://{HOST}:{port}"
    report = {}
    with RealtimeGcsRun(vehicle, link_url, seed=3, operator_config=config) as run:
        run.start(duration=60.0)
        try:
            asyncio.run(asyncio.wait_for(_fly(run, sdk_url, report), BOUND_S))
            run.sleep(0.05)
            res = run.result()
        finally:
            run.stop()
    check_disarm_on_next_tick(res)
    stats = run.session.link.stats
    assert run.session.link.drops["not_allowed_sysid"] == 0 and stats["accepted"] > 0
    print(f"MAVSDK ({link_url}): {report['params'][0]} int + {report['params'][1]} float parameters, "
          f"forward {report['dx']:.3f} m in 2 s, {stats['accepted']} packets accepted")


async def _refused(run, url, report):
    cfg = mavsdk.Configuration.create_manual(200, 190, True)  # an id the link does not obey
    sdk = mavsdk.Mavsdk(cfg)
    try:
        await sdk.add_any_connection(url)
        system = await sdk.first_autopilot(timeout_s=10.0)
        assert system is not None, "the refusal's heartbeat should let MAVSDK find the vehicle"
        with pytest.raises(ActionError) as err:
            await ActionAsync(system).arm()
        report["result"] = err.value.result
    finally:
        sdk.destroy()


def test_mavsdk_with_a_foreign_sysid_is_refused_visibly(vehicle):
    """A MAVSDK whose system id is not allowed, sending to the listening link: it still finds the vehicle
    (the refusal carries a heartbeat), its arm is answered DENIED at once rather than timing out, and
    nothing arms."""
    port = free_udp_port()
    report = {}
    with RealtimeGcsRun(vehicle, f"udpin:{HOST}:{port}", seed=3) as run:
        run.start(duration=30.0)
        try:
            asyncio.run(asyncio.wait_for(_refused(run, f"udpout://{HOST}:{port}", report), BOUND_S))
            res = run.result()
        finally:
            run.stop()
    assert report["result"].name == "COMMAND_DENIED"
    assert not res.armed.any() and (res.force == 0).all()
    assert run.session.link.drops["not_allowed_sysid"] > 0 and run.session.link.stats["accepted"] == 0
