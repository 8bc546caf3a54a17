"""Replaying a recording over Zenoh at the recorded pace, so a viewer or a process can watch again.

Rules:
1. A pure plan, then a thin shell. ``plan`` turns recorded messages into timed actions (no
   clock, no I/O); ``Replayer`` executes them on an open Zenoh session.
2. Each protocol message (msgpack channels; the Foxglove ``/scene`` is not traffic) is put on
   its recorded topic at ``(log_time - first_log_time) / speed`` seconds after the start, bytes
   unchanged, in log-time order, with congestion control ``BLOCK`` so nothing is dropped.
3. Liveliness events become liveliness tokens again (declared at ``put``, undeclared at
   ``delete``), so a watcher sees agents come and go. A recorded ``world_info`` is served by a
   queryable on its key from its log time on, as a world would; it is not put.
4. ``swarm`` renames the swarm chunk of every key (``tfa/<old>/...`` -> ``tfa/<new>/...``) and
   the ``swarm`` field of WorldInfo; nothing else in a payload is touched.
5. Pacing: when behind (a slow machine or a huge speed) messages go out at once, never
   skipped; ``speed = inf`` replays as fast as the session takes them.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any, Literal

import zenoh

from deploy.recording.mcap_io import RecordedMessage, iter_messages
from protocol.errors import ConfigError, ProtocolError, RecordingError
from protocol.keys import check_swarm
from protocol.messages import LivelinessEvent, WorldInfo

Kind = Literal["put", "token", "untoken", "info"]


@dataclass(frozen=True)
class Action:
    """One timed step of a replay.

    Attributes:
        at: Seconds after the start of the replay.
        kind: ``put`` (data), ``token``/``untoken`` (liveliness), ``info`` (serve WorldInfo).
        key: The (renamed) key expression.
        data: The payload (empty for tokens).
    """

    at: float
    kind: Kind
    key: str
    data: bytes


def rename_key(key: str, swarm: str | None) -> str:
    """``tfa/<old>/rest`` -> ``tfa/<swarm>/rest``; other keys and ``swarm=None`` unchanged."""
    if swarm is None:
        return key
    parts = key.split("/", 2)
    if len(parts) == 3 and parts[0] == "tfa":
        return f"tfa/{swarm}/{parts[2]}"
    return key


def plan(messages: Iterable[RecordedMessage], speed: float = 1.0,
         swarm: str | None = None) -> list[Action]:
    """The actions of a replay (rules 2-5).

    Args:
        messages: Recorded protocol messages in log-time order.
        speed: Replay speed factor (> 0; ``inf`` for no pacing).
        swarm: New swarm name, or None to keep the recorded one.

    Raises:
        ConfigError: for a speed that is not > 0 or a bad swarm name.
    """
    if not (speed > 0):
        raise ConfigError(f"--speed must be > 0, got {speed}")
    if swarm is not None:
        try:
            check_swarm(swarm)
        except ProtocolError as exc:
            raise ConfigError(f"--swarm: {exc.detail}") from None
    out: list[Action] = []
    first: int | None = None
    for msg in messages:
        first = msg.log_time if first is None else first
        at = 0.0 if math.isinf(speed) else (msg.log_time - first) / 1e9 / speed
        key = rename_key(msg.topic, swarm)
        if msg.tfa_type == "liveliness":
            try:
                event = LivelinessEvent.decode(msg.data)
            except ProtocolError:
                continue
            out.append(Action(at, "token" if event.kind == "put" else "untoken",
                              rename_key(event.key, swarm), b""))
        elif msg.tfa_type == "world_info":
            data = msg.data
            if swarm is not None:
                with contextlib.suppress(ProtocolError):
                    data = dataclasses.replace(WorldInfo.decode(data), swarm=swarm).encode()
            out.append(Action(at, "info", key, data))
        else:
            out.append(Action(at, "put", key, msg.data))
    return out


class Replayer:
    """Executes a plan on an open Zenoh session (rule 1's shell).

    Args:
        session: An open Zenoh session (the caller owns and closes it).
        clock: Monotonic seconds (``time.monotonic``).
        sleep: Sleeps seconds (``time.sleep``); pacing only, never synchronisation.
    """

    def __init__(self, session: zenoh.Session, clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        self._session = session
        self._clock = clock
        self._sleep = sleep
        self._publishers: dict[str, Any] = {}
        self._tokens: dict[str, Any] = {}
        self._infos: dict[str, bytes] = {}
        self._queryables: dict[str, Any] = {}
        self._lock = threading.Lock()
        #: Actions done, and the largest lateness seen (s).
        self.done = 0
        self.max_late = 0.0

    def _publisher(self, key: str) -> Any:
        pub = self._publishers.get(key)
        if pub is None:
            pub = self._session.declare_publisher(
                key, congestion_control=zenoh.CongestionControl.BLOCK)
            self._publishers[key] = pub
        return pub

    def wait_for_subscribers(self, actions: list[Action], timeout: float) -> bool:
        """Waits (up to ``timeout`` s) until the first data key has a matching subscriber."""
        key = next((a.key for a in actions if a.kind == "put"), None)
        if key is None or timeout <= 0:
            return key is None
        matched = threading.Event()
        pub = self._publisher(key)
        listener = pub.declare_matching_listener(
            lambda status: matched.set() if status.matching else None)
        try:
            return bool(pub.matching_status.matching) or matched.wait(timeout)
        finally:
            listener.undeclare()

    def _serve_info(self, key: str, data: bytes) -> None:
        with self._lock:
            self._infos[key] = data
        if key in self._queryables:
            return

        def reply(query: zenoh.Query) -> None:
            with self._lock:
                payload = self._infos[key]
            query.reply(key, payload)

        self._queryables[key] = self._session.declare_queryable(key, reply)

    def run(self, actions: list[Action], progress: Callable[[int], None] | None = None) -> None:
        """Runs every action at its time; returns when the last one is done."""
        start = self._clock()
        for action in actions:
            wait = start + action.at - self._clock()
            if wait > 0:
                self._sleep(wait)
            else:
                self.max_late = max(self.max_late, -wait)
            if action.kind == "put":
                self._publisher(action.key).put(action.data)
            elif action.kind == "token":
                if action.key not in self._tokens:
                    self._tokens[action.key] = self._session.liveliness().declare_token(
                        action.key)
            elif action.kind == "untoken":
                token = self._tokens.pop(action.key, None)
                if token is not None:
                    token.undeclare()
            else:
                self._serve_info(action.key, action.data)
            self.done += 1
            if progress is not None:
                progress(self.done)

    def close(self) -> None:
        """Undeclares tokens, queryables and publishers."""
        for group in (self._tokens, self._queryables, self._publishers):
            for entity in group.values():
                entity.undeclare()
            group.clear()

    def __enter__(self) -> Replayer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def load_plan(path: str, speed: float, swarm: str | None) -> list[Action]:
    """The plan of a recording file; RecordingError when it holds no protocol message."""
    actions = plan(iter_messages(path), speed, swarm)
    if not actions:
        raise RecordingError(f"{path} holds no protocol messages to replay")
    return actions
