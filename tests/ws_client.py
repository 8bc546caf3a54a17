"""A minimal Foxglove WebSocket client side for tests (JSON control frames only)."""

from __future__ import annotations

import json
from typing import Any


def recv_json(ws: Any, op: str, timeout: float = 20.0) -> dict:
    """Receives frames until a JSON control message with ``"op" == op``; returns it."""
    while True:
        frame = ws.recv(timeout=timeout)
        if isinstance(frame, str):
            msg = json.loads(frame)
            if msg.get("op") == op:
                return msg
