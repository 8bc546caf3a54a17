"""Foxglove-decodable forms of the protocol messages: JSON with a JSON Schema.

Foxglove and Lichtblick cannot decode msgpack, so every recording and the live view carry the
world state (and, in ``tfa spawn`` recordings, the commands) a second time, as JSON channels a
Plot, Raw Messages or State Transitions panel reads.

Rules:
1. ``/world_state``: one message per ``WorldState``: ``t``, ``tick``, ``n`` and ``robots``, a
   list of ``{id, x, y, vx, vy, speed, alive}`` in the world frame (units, units/s). A Plot panel
   plots robot 3's x with the message path ``/world_state.robots[:]{id==3}.x``.
2. ``/commands``: one message per ``Command``: ``{id, seq, t, vx, vy}`` (compass frame, whose
   axes are the world's). Plot: ``/commands{id==3}.vx``.
3. Message encoding ``json``, schema encoding ``jsonschema``; bytes are ``json.dumps`` with fixed
   separators, so the same state always gives the same bytes. The raw msgpack channels stay
   as they were on the wire; these channels are derived from them and never read back.
4. Cost: about 16 µs and 150 bytes (before compression) per robot and state, so a recorded
   state of 1e5 robots takes about 1.6 s more to write; ``--record-every`` thins big runs.
"""

from __future__ import annotations

import json
import math
from typing import Any

from protocol.messages import Command, WorldState

STATE_TOPIC = "/world_state"
COMMANDS_TOPIC = "/commands"
MESSAGE_ENCODING = "json"
SCHEMA_ENCODING = "jsonschema"
STATE_SCHEMA_NAME = "tfa.WorldState"
COMMAND_SCHEMA_NAME = "tfa.Command"

_NUMBER = {"type": "number"}
STATE_SCHEMA: dict[str, Any] = {
    "title": STATE_SCHEMA_NAME,
    "type": "object",
    "properties": {
        "t": {"type": "number", "description": "world time, s"},
        "tick": {"type": "integer", "description": "physics tick, t = tick * dt"},
        "n": {"type": "integer", "description": "robots in this state"},
        "robots": {"type": "array", "items": {
            "type": "object",
            "properties": {
                "id": {"type": "integer"},
                "x": {**_NUMBER, "description": "world frame x (east), units"},
                "y": {**_NUMBER, "description": "world frame y (north), units"},
                "vx": {**_NUMBER, "description": "applied velocity x, units/s"},
                "vy": {**_NUMBER, "description": "applied velocity y, units/s"},
                "speed": {**_NUMBER, "description": "|v|, units/s"},
                "alive": {"type": "boolean", "description": "false once its agent is gone"},
            },
            "required": ["id", "x", "y", "vx", "vy", "speed", "alive"]}},
    },
    "required": ["t", "tick", "n", "robots"],
}
COMMAND_SCHEMA: dict[str, Any] = {
    "title": COMMAND_SCHEMA_NAME,
    "type": "object",
    "properties": {
        "id": {"type": "integer", "description": "robot id"},
        "seq": {"type": "integer", "description": "seq of the sense reply it answers"},
        "t": {"type": "number", "description": "agent's monotonic clock, s"},
        "vx": {**_NUMBER, "description": "commanded velocity x (compass frame), units/s"},
        "vy": {**_NUMBER, "description": "commanded velocity y (compass frame), units/s"},
    },
    "required": ["id", "seq", "t", "vx", "vy"],
}


def schema_bytes(schema: dict[str, Any]) -> bytes:
    """The schema as stored in an MCAP Schema record."""
    return json.dumps(schema, separators=(",", ":"), sort_keys=True).encode()


def encode(message: dict[str, Any]) -> bytes:
    """Deterministic JSON bytes (rule 3)."""
    return json.dumps(message, separators=(",", ":"), allow_nan=False).encode()


def state_json(state: WorldState) -> dict[str, Any]:
    """The ``/world_state`` message of a WorldState (rule 1)."""
    ids = [int(i) for i in state.ids]
    pos = state.pos.tolist()
    vel = state.vel.tolist()
    alive = [bool(a) for a in state.alive]
    robots = [{"id": i, "x": p[0], "y": p[1], "vx": v[0], "vy": v[1],
               "speed": math.hypot(v[0], v[1]), "alive": a}
              for i, p, v, a in zip(ids, pos, vel, alive, strict=True)]
    return {"t": float(state.t), "tick": int(state.tick), "n": len(ids), "robots": robots}


def command_json(command: Command) -> dict[str, Any]:
    """The ``/commands`` message of a Command (rule 2)."""
    vx, vy = (float(c) for c in command.vel)
    return {"id": int(command.id), "seq": int(command.seq), "t": float(command.t),
            "vx": vx, "vy": vy}
