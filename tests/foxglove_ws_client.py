"""A minimal client of the Foxglove WebSocket protocol, written for the tests from the
published specification (foxglove/ws-protocol, docs/spec.md) with the ``websockets``
package. It shares no code with the server it talks to (Foxglove's SDK), so the live-stream
tests check the wire, not the SDK against itself.

The spec names its subprotocol ``foxglove.websocket.v1``; Foxglove's SDK servers (and the
ROS bridge built on them, from 3.x) accept only ``foxglove.sdk.v1``, the same protocol
under a new name (Foxglove's stated position; Lichtblick added the name in late 2025). The
client asks for that one: a client asking for the old name gets HTTP 400.

What the spec says and this client uses:
- text frames are JSON with an ``op``: the server sends ``serverInfo`` then ``advertise``
  (``channels``: ``id``, ``topic``, ``encoding``, ``schemaName``, ``schema``); the client
  sends ``subscribe`` (``subscriptions``: ``id``, ``channelId``) and ``unsubscribe``;
- binary frames start with an opcode byte: 0x01 message data (uint32 subscription id,
  uint64 log time in nanoseconds, then the payload), 0x02 time (uint64 nanoseconds); all
  integers little-endian.
"""

from __future__ import annotations

import asyncio
import json
import struct
from dataclasses import dataclass, field
from typing import Any

import websockets

SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA, TIME = 0x01, 0x02


@dataclass
class Received:
    """What a client saw: the advertised channels by topic, the messages per topic as
    (log time ns, payload bytes), and the times the server broadcast."""

    server_info: dict[str, Any] = field(default_factory=dict)
    channels: dict[str, dict[str, Any]] = field(default_factory=dict)
    messages: dict[str, list[tuple[int, bytes]]] = field(default_factory=dict)
    times_ns: list[int] = field(default_factory=list)


async def _advertised(socket: Any, received: Received, topics: set[str], timeout_s: float) -> None:
    """Read frames until every topic in ``topics`` is advertised."""
    while not topics <= set(received.channels):
        _decode(await asyncio.wait_for(socket.recv(), timeout_s), {}, received)


def _decode(frame: str | bytes, by_subscription: dict[int, str], received: Received) -> None:
    if isinstance(frame, str):
        message = json.loads(frame)
        if message["op"] == "serverInfo":
            received.server_info = message
        elif message["op"] == "advertise":
            for channel in message["channels"]:
                received.channels[channel["topic"]] = channel
    elif frame[0] == MESSAGE_DATA:
        subscription, log_time = struct.unpack_from("<IQ", frame, 1)
        received.messages.setdefault(by_subscription[subscription], []).append((log_time, bytes(frame[13:])))
    elif frame[0] == TIME:
        received.times_ns.append(struct.unpack_from("<Q", frame, 1)[0])


async def subscribe(
    url: str, topics: list[str], timeout_s: float = 60.0
) -> tuple[Any, Received, dict[int, str]]:
    """Connect, wait for ``topics`` to be advertised and subscribe to them (subscription
    ids 1, 2, ...)."""
    socket = await websockets.connect(url, subprotocols=[SUBPROTOCOL], max_size=None, open_timeout=timeout_s)
    assert socket.subprotocol == SUBPROTOCOL, socket.subprotocol
    received = Received()
    await _advertised(socket, received, set(topics), timeout_s)
    by_subscription = {number: topic for number, topic in enumerate(topics, start=1)}
    request = [
        {"id": number, "channelId": received.channels[topic]["id"]}
        for number, topic in by_subscription.items()
    ]
    await socket.send(json.dumps({"op": "subscribe", "subscriptions": request}))
    return socket, received, by_subscription


async def read_until_closed(url: str, topics: list[str], timeout_s: float = 300.0) -> Received:
    """Subscribe to ``topics`` and read until the server closes the connection."""
    socket, received, by_subscription = await subscribe(url, topics)
    try:
        async with asyncio.timeout(timeout_s):
            async for frame in socket:
                _decode(frame, by_subscription, received)
    except websockets.ConnectionClosed:
        pass
    return received


async def read_then_leave(url: str, topics: list[str], count: int, timeout_s: float = 300.0) -> Received:
    """Subscribe, read ``count`` messages, then drop the connection without a closing handshake."""
    socket, received, by_subscription = await subscribe(url, topics)
    async with asyncio.timeout(timeout_s):
        while sum(len(v) for v in received.messages.values()) < count:
            _decode(await socket.recv(), by_subscription, received)
    socket.transport.abort()  # vanish: no close frame
    return received


async def subscribe_and_stall(url: str, topics: list[str], hold_s: float) -> None:
    """Subscribe, then read nothing more for ``hold_s`` seconds (a client that hangs)."""
    socket, _, _ = await subscribe(url, topics)
    socket.transport.pause_reading()  # the socket's buffer fills; the server must not wait on it
    await asyncio.sleep(hold_s)
    socket.transport.abort()
