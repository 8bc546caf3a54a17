"""A minimal Foxglove WebSocket client side for tests: JSON control frames, advertised
channels and the binary Message Data frames (opcode 1) of a subscription."""

from __future__ import annotations

import json
import struct
from collections.abc import Collection
from typing import Any


def recv_json(ws: Any, op: str, timeout: float = 20.0) -> dict:
    """Receives frames until a JSON control message with ``"op" == op``; returns it."""
    while True:
        frame = ws.recv(timeout=timeout)
        if isinstance(frame, str):
            msg = json.loads(frame)
            if msg.get("op") == op:
                return msg


def advertised(ws: Any, topics: Collection[str]) -> dict[str, dict]:
    """Reads ``advertise`` messages until every one of ``topics`` is advertised; returns every
    channel advertised so far, by topic."""
    channels: dict[str, dict] = {}
    while not set(topics) <= set(channels):
        for ch in recv_json(ws, "advertise")["channels"]:
            channels[ch["topic"]] = ch
    return channels


def message_data(frame: Any) -> tuple[int, bytes] | None:
    """``(subscription id, payload)`` of a Message Data frame (opcode 1), else None."""
    if isinstance(frame, bytes) and frame[0] == 1:
        sub_id, _log_time = struct.unpack_from("<IQ", frame, 1)
        return int(sub_id), frame[13:]
    return None
