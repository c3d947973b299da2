"""A minimal Foxglove WebSocket client (subprotocol ``foxglove.sdk.v1``) for the tests."""

from __future__ import annotations

import asyncio
import contextlib
import json
import struct
from typing import Any

import websockets

SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 0x01  # binary opcode of a message


async def collect(
    url: str,
    topics: list[str],
    until: Any,
    timeout: float = 60.0,
    max_messages: int | None = None,
) -> tuple[dict[str, Any], dict[str, list[tuple[int, bytes]]]]:
    """Connect, subscribe to ``topics`` and gather ``(log_time, payload)`` per topic.

    Stops when ``until(messages)`` is true, after ``max_messages`` in all, when the server
    closes, or after ``timeout`` seconds. Returns the serverInfo and the messages.
    """
    out: dict[str, list[tuple[int, bytes]]] = {t: [] for t in topics}
    info: dict[str, Any] = {}
    by_sub: dict[int, str] = {}
    async with websockets.connect(url, subprotocols=[SUBPROTOCOL], max_size=None) as ws:
        assert ws.subprotocol == SUBPROTOCOL

        async def run() -> None:
            total = 0
            async for raw in ws:
                if isinstance(raw, str):
                    msg = json.loads(raw)
                    if msg["op"] == "serverInfo":
                        info.update(msg)
                    elif msg["op"] == "advertise":
                        subs = []
                        for ch in msg["channels"]:
                            if ch["topic"] in out and ch["topic"] not in by_sub.values():
                                sid = len(by_sub) + 1
                                by_sub[sid] = ch["topic"]
                                subs.append({"id": sid, "channelId": ch["id"]})
                        if subs:
                            await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                    continue
                if raw[0] != MESSAGE_DATA:
                    continue
                sid, log_time = struct.unpack_from("<IQ", raw, 1)
                out[by_sub[sid]].append((log_time, bytes(raw[13:])))
                total += 1
                if until(out) or (max_messages is not None and total >= max_messages):
                    return

        with contextlib.suppress(TimeoutError, websockets.ConnectionClosed):
            await asyncio.wait_for(run(), timeout)
    return info, out
