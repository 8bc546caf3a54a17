"""The channels a recording derives from its protocol messages, for Foxglove and Lichtblick.

Rules:
1. Derived from the raw msgpack channels as they are written, never instead of them: the raw
   bytes are written first and untouched; a message that does not decode yields nothing here.
2. ``/world_state`` (JSON, ``deploy.view.json_channels``) for every ``world_state``, and
   ``/commands`` (JSON) for every ``command``: what a Plot panel reads.
3. ``/scene`` (``foxglove.SceneUpdate``, protobuf, ``deploy.view.scene``) once the scenario is
   known, at most one per ``1/scene_rate_hz`` slot of log time (``SceneGate``) and none for a
   state of more than ``MAX_SCENE_ROBOTS`` robots.
4. Each derived channel numbers its messages from 0 (its own sequence), like every channel.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from mcap.writer import Writer

from deploy.view import json_channels as jc
from protocol.errors import ProtocolError
from protocol.messages import Command, WorldState
from world.scenario import Scenario

#: ``(channel id, log time, data)`` -> None: how a derived message reaches the file.
AddMessage = Callable[[int, int, bytes], None]


class DerivedChannels:
    """Registers and writes the derived channels of one MCAP ``Writer``.

    Args:
        writer: The started writer.
        add: Writes one message on a channel (with that channel's sequence number).
        scene: Write ``/scene`` (rule 3).
        scene_rate_hz: Largest rate of scene updates, per second of log time.
    """

    def __init__(self, writer: Writer, add: AddMessage, scene: bool = True,
                 scene_rate_hz: float = 10.0) -> None:
        self._writer = writer
        self._add = add
        self._scene_on = scene
        self._scene_rate_hz = scene_rate_hz
        self._scene_gate: Any = None
        self._channels: dict[str, int] = {}
        self.scenario: Scenario | None = None
        #: Scene updates written.
        self.scene_count = 0

    def _json_channel(self, topic: str, name: str, schema: dict[str, Any], source: str) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            sid = self._writer.register_schema(name, jc.SCHEMA_ENCODING, jc.schema_bytes(schema))
            cid = self._writer.register_channel(topic, jc.MESSAGE_ENCODING, sid,
                                                metadata={"derived_from": source})
            self._channels[topic] = cid
        return cid

    def _scene_channel(self) -> int:
        from deploy.view import scene as fs

        cid = self._channels.get(fs.SCENE_TOPIC)
        if cid is None:
            sid = self._writer.register_schema(fs.SCHEMA_NAME, fs.SCHEMA_ENCODING,
                                               fs.schema_data())
            cid = self._writer.register_channel(fs.SCENE_TOPIC, fs.SCHEMA_ENCODING, sid,
                                                metadata={"derived_from": "world_state"})
            self._channels[fs.SCENE_TOPIC] = cid
        return cid

    def command(self, data: bytes, log_time: int) -> None:
        """``/commands`` of one raw command (rule 2)."""
        try:
            cmd = Command.decode(data)
        except ProtocolError:
            return
        cid = self._json_channel(jc.COMMANDS_TOPIC, jc.COMMAND_SCHEMA_NAME, jc.COMMAND_SCHEMA,
                                 "command")
        self._add(cid, log_time, jc.encode(jc.command_json(cmd)))

    def world_state(self, state: WorldState, log_time: int) -> None:
        """``/world_state`` and, when due, ``/scene`` of one decoded state (rules 2-3)."""
        cid = self._json_channel(jc.STATE_TOPIC, jc.STATE_SCHEMA_NAME, jc.STATE_SCHEMA,
                                 "world_state")
        self._add(cid, log_time, jc.encode(jc.state_json(state)))
        if not self._scene_on or self.scenario is None:
            return
        from deploy.view.scene import SceneGate, encode_scene

        if self._scene_gate is None:
            self._scene_gate = SceneGate(self._scene_rate_hz)
        if not self._scene_gate.due(log_time, len(state.ids)):
            return
        payload = encode_scene(state, self.scenario, log_time)
        if payload is None:
            return
        self._add(self._scene_channel(), log_time, payload)
        self.scene_count += 1
