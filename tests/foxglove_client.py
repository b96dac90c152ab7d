"""A Foxglove WebSocket client for tests: connect, read the channels, subscribe, receive message data.

It speaks the v1 message set of Foxglove's WebSocket protocol (``serverInfo``, ``advertise``,
``subscribe``, binary *message data*: opcode 0x01, uint32 subscription id, uint64 log time, payload)
with the ``websockets`` package. It offers the protocol's two names for it: ``foxglove.websocket.v1``
and ``foxglove.sdk.v1`` (foxglove-sdk 0.30 accepts only the second, with the same messages).
"""

import asyncio
import json
import struct
import time

SUBPROTOCOLS = ["foxglove.websocket.v1", "foxglove.sdk.v1"]
MESSAGE_DATA = 0x01


async def _session(url: str, topic: str, n: int, timeout: float) -> dict:
    import websockets  # noqa: PLC0415 - the test extra

    deadline = time.monotonic() + timeout
    async with websockets.connect(url, subprotocols=SUBPROTOCOLS, open_timeout=timeout) as ws:
        got = {"subprotocol": ws.subprotocol, "server_info": None, "channels": {}, "messages": []}
        sub = 1
        while len(got["messages"]) < n:
            frame = await asyncio.wait_for(ws.recv(), max(0.01, deadline - time.monotonic()))
            if isinstance(frame, str):
                msg = json.loads(frame)
                if msg["op"] == "serverInfo":
                    got["server_info"] = msg
                elif msg["op"] == "advertise":
                    for ch in msg["channels"]:
                        got["channels"][ch["topic"]] = ch
                        if ch["topic"] == topic:
                            await ws.send(json.dumps({"op": "subscribe",
                                                      "subscriptions": [{"id": sub, "channelId": ch["id"]}]}))
            elif frame[0] == MESSAGE_DATA:
                sid, log_time = struct.unpack_from("<IQ", frame, 1)
                if sid == sub:
                    got["messages"].append((log_time, _decode(got["channels"][topic], frame[13:])))
        return got


def _decode(channel: dict, data: bytes) -> dict:
    """A message as a dict: JSON, or ROS 1 through the channel's ros1msg schema."""
    if channel["encoding"] == "ros1":
        from rov_hil.runtime.log_ros1 import parse_schema  # noqa: PLC0415

        return parse_schema(channel["schemaName"], channel["schema"]).unpack(data)
    return json.loads(data)


def receive(url: str, topic: str, n: int = 1, timeout: float = 10.0) -> dict:
    """Connect to ``url``, subscribe to ``topic`` once advertised and collect ``n`` messages on it.

    Returns the chosen subprotocol, the ``serverInfo`` message, the advertised channels by topic
    and the messages as (log time [ns], the decoded message: JSON or ROS 1); raises ``TimeoutError`` after ``timeout`` [s].
    """
    return asyncio.run(_session(url, topic, n, timeout))


def receive_with_retry(url: str, topic: str, n: int = 1, timeout: float = 30.0) -> dict:
    """:func:`receive`, connecting again until the server listens (a node still starting), bounded."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            return receive(url, topic, n, timeout=max(1.0, deadline - time.monotonic()))
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)
