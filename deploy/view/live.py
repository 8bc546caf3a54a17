"""Live view: WorldStates served over the Foxglove WebSocket protocol on localhost.

Rules:
1. It owns one foxglove-sdk WebSocket server (its own ``foxglove.Context``, so two servers in
   a process never mix channels) with two channels: ``/scene`` (``foxglove.SceneUpdate``,
   protobuf, drawn by ``deploy.view.scene``, at most one per ``1/scene_rate_hz`` slot of
   log time) and ``/world_state`` (JSON, ``deploy.view.json_channels``, as in recordings).
2. It must not know where states come from: ``tfa sim``, ``tfa spawn`` or a replay call
   ``publish(state)``; ``McapRecorder(live=port)`` forwards every state it records.
3. Clients connect to ``ws://host:port`` with subprotocol ``foxglove.sdk.v1`` or
   ``foxglove.websocket.v1`` (``deploy.view.ws_compat``: the SDK server itself sits on an
   ephemeral port of 127.0.0.1). It binds 127.0.0.1 by default and is a context manager;
   ``close()`` stops the server.
4. Without a scenario it serves states only (a scene needs SR, d_u and obstacles).
5. ``wait_for_viewer()`` blocks until a client has subscribed to a channel.
"""

from __future__ import annotations

import argparse
import threading
import time
from types import TracebackType
from typing import Any

import foxglove
from foxglove import messages as fm
from foxglove.websocket import ServerListener

from deploy.view import json_channels as jc
from deploy.view import scene as fs
from deploy.view.ws_compat import CompatFrontDoor
from protocol.errors import LaunchError
from protocol.messages import WorldState
from world.scenario import Scenario

STATE_TOPIC = jc.STATE_TOPIC
STATE_SCHEMA = jc.STATE_SCHEMA


def add_live_argument(parser: argparse.ArgumentParser) -> None:
    """Adds ``--live [PORT]`` (default port 8765 when given without a value)."""
    parser.add_argument("--live", type=int, nargs="?", const=8765, default=None, metavar="PORT",
                        help="serve the scene live to Foxglove on ws://127.0.0.1:PORT "
                             "(default 8765)")


def add_live_wait_argument(parser: argparse.ArgumentParser) -> None:
    """Adds ``--live-wait``: start the run only once a viewer has subscribed."""
    parser.add_argument("--live-wait", action="store_true",
                        help="with --live: start only once a viewer has connected and "
                             "subscribed")


class _Viewers(ServerListener):
    """The SDK's server listener: sets ``subscribed`` on the first subscription."""

    def __init__(self) -> None:
        self.subscribed = threading.Event()

    def on_subscribe(self, client: Any, channel: Any) -> None:
        self.subscribed.set()


class LiveScene:
    """A Foxglove WebSocket server of world states.

    Args:
        port: TCP port; 0 lets the OS choose (read ``port`` after ``open``).
        host: Interface to bind.
        scenario: For the scene; None serves ``/world_state`` only until ``set_scenario``.
        scene_rate_hz: Largest rate of scene updates, per second of log time.
    """

    def __init__(self, port: int = 8765, host: str = "127.0.0.1",
                 scenario: Scenario | None = None, scene_rate_hz: float = 10.0) -> None:
        self._want_port = port
        self._host = host
        self._scenario = scenario
        self._gate = fs.SceneGate(scene_rate_hz)
        self._server: Any = None
        self._door: CompatFrontDoor | None = None
        self._viewers = _Viewers()
        self._context: Any = None
        self._scene: Any = None
        self._state: Any = None
        self.sent = 0

    @property
    def port(self) -> int:
        """The port the server listens on (after ``open``)."""
        if self._door is None:
            raise LaunchError("the live server is not open")
        return self._door.port

    @property
    def url(self) -> str:
        return f"ws://{self._host}:{self.port}"

    def open(self) -> LiveScene:
        """Starts the server; raises LaunchError if the port cannot be bound."""
        if self._server is not None:
            return self
        self._context = foxglove.Context()
        schema = fm.SceneUpdate.get_schema()
        self._scene = foxglove.Channel(fs.SCENE_TOPIC, schema=schema,
                                       message_encoding=fs.SCHEMA_ENCODING,
                                       context=self._context)
        self._state = foxglove.Channel(STATE_TOPIC, schema=STATE_SCHEMA, context=self._context)
        try:
            self._door = CompatFrontDoor(self._host, self._want_port, 0)
        except OSError as exc:
            self.close()
            raise LaunchError(f"cannot serve Foxglove on {self._host}:{self._want_port}: "
                              f"{exc.strerror or exc}") from None
        try:
            self._server = foxglove.start_server(name="tfa-swarm", host="127.0.0.1", port=0,
                                                 context=self._context,
                                                 server_listener=self._viewers)
        except Exception as exc:  # the SDK raises its own error type with the OS reason
            self.close()
            raise LaunchError(f"cannot serve Foxglove on 127.0.0.1 (the SDK server): "
                              f"{exc}") from None
        self._door.upstream = int(self._server.port)
        return self

    def wait_for_viewer(self, timeout: float | None = None) -> bool:
        """Blocks until a viewer has subscribed to a channel (rule 5); False on timeout.

        Waits in short slices, so Ctrl-C interrupts it.
        """
        deadline = None if timeout is None else time.monotonic() + timeout
        while not self._viewers.subscribed.wait(0.25):
            if deadline is not None and time.monotonic() >= deadline:
                return False
        return True

    def set_scenario(self, scenario: Scenario) -> None:
        """Sets (or replaces) the scenario the scene is drawn from."""
        self._scenario = scenario

    def publish(self, state: WorldState, log_time: int | None = None) -> None:
        """Serves one state (and, at most ``scene_rate_hz``, its scene).

        Args:
            state: The world state.
            log_time: Nanoseconds; defaults to the wall clock.
        """
        if self._server is None:
            raise LaunchError("the live server is not open")
        stamp = time.time_ns() if log_time is None else int(log_time)
        self._state.log(jc.state_json(state), log_time=stamp)
        if self._scenario is not None and self._gate.due(stamp, len(state.ids)):
            payload = fs.encode_scene(state, self._scenario, stamp)
            if payload is not None:
                self._scene.log(payload, log_time=stamp)
        self.sent += 1

    def close(self) -> None:
        """Stops the server; safe to call twice."""
        if self._door is not None:
            door, self._door = self._door, None
            door.close()
        if self._server is not None:
            server, self._server = self._server, None
            server.stop()
        for channel in (self._scene, self._state):
            if channel is not None:
                channel.close()
        self._scene = self._state = self._context = None

    def __enter__(self) -> LiveScene:
        return self.open()

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()
