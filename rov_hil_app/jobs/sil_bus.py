"""``rov-hil sil --bus can|mavlink``: its command-line options and the check of its CAN log.

With ``--bus`` the loop test runs the vehicle's own processes (:mod:`rov_hil_app.jobs.sil`): the
control node, the driver node on the simulated bus (DroneCAN on an emulated slcan pty, or the
MAVLink I/O board on loopback UDP) and the simulated vehicle with its device firmware, in lockstep
or in real time. ``--can-log`` writes every frame of the simulated CAN bus in candump format,
stamped with the simulated time of its tick; :func:`command_log_matches` checks it against the
commanded thrust tick by tick.
"""

from __future__ import annotations

import numpy as np

BUSES = ("can", "mavlink")


def add_bus_arguments(parser) -> None:
    """Add ``--bus``, ``--bus-config`` and ``--can-log`` to an :mod:`argparse` parser."""
    parser.add_argument("--bus", choices=BUSES, default=None,
                        help="the driver node in the loop against the simulated bus firmware: DroneCAN on an "
                             "emulated slcan pty, or the MAVLink I/O board on loopback UDP")
    parser.add_argument("--bus-config", default=None, metavar="NAME_OR_PATH",
                        help="[bus] config (config/buses/NAME.toml or a file); default sim_slcan_pty / sim_mavlink_udp")
    parser.add_argument("--can-log", default=None, metavar="FILE",
                        help="candump .log of every frame on the simulated CAN bus (--bus can)")


def command_log_matches(can_log, timeseries: dict, rate_hz: float, thrust_map) -> dict:
    """Check the RawCommand transfers of a candump log against the commanded thrust, tick by tick.

    Each log transfer of ``uavcan.equipment.esc.RawCommand`` is decoded with the ``dronecan``
    package (:func:`drivers.can.candump.read_transfers`); the first one of tick ``k`` (its time
    stamp is the tick's simulation time) must equal the int14 values of the commanded thrust
    ``u_cmd1..8`` of that tick through the documented map ``force_to_normalized`` →
    ``normalized_to_int14``, or zeros when the tick was disarmed.

    Returns
    -------
    dict
        ``ticks`` compared, ``matched``, ``mismatched`` (first few as ``(k, logged, expected)``),
        ``missing`` ticks without a logged command.
    """
    from drivers.can import candump, codec  # noqa: PLC0415
    from rov_hil.allocation.thruster_map import normalized_to_int14  # noqa: PLC0415

    logged: dict[int, tuple] = {}
    for tr in candump.read_transfers(can_log, dtid=codec.RawCommand.DTID):
        k = int(round(tr.t * rate_hz))
        logged.setdefault(k, tuple(int(v) for v in tr.message.cmd))
    n_th = sum(1 for c in timeseries if c.startswith("u_cmd"))
    force = np.column_stack([timeseries[f"u_cmd{i + 1}"] for i in range(n_th)])
    armed = timeseries["armed"]
    ticks = np.round(timeseries["t"] * rate_hz).astype(int)
    matched, missing, bad = 0, [], []
    for row, k in enumerate(ticks):
        expected = tuple(int(v) for v in normalized_to_int14(thrust_map.force_to_normalized(force[row]))) \
            if armed[row] else (0,) * n_th
        got = logged.get(int(k))
        if got is None:
            missing.append(int(k))
        elif got == expected:
            matched += 1
        else:
            bad.append((int(k), got, expected))
    return {"ticks": len(ticks), "matched": matched, "mismatched": len(bad), "first_mismatches": bad[:5],
            "missing": missing[:20], "n_missing": len(missing), "transfers_in_log": len(logged)}
