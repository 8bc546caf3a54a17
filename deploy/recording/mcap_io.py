"""MCAP recordings: the one writer and the one reader every command uses.

Rules:
1. Channels carry protocol messages exactly as they are on the wire: message encoding
   ``msgpack``, no schema, topic = the Zenoh key expression, channel metadata ``tfa_type`` =
   the message's type tag (``world_state``, ``command``, ...).
2. The scenario goes in as MCAP metadata ``scenario`` (``toml``, ``name``, ``seed``); the run
   as metadata ``run`` (``source``: ``sim`` or ``spawn``, ``swarm``, ``protocol_version``).
3. Writers are context managers and always ``finish()`` the file; chunks are small (64 KiB by
   default), and the open chunk is closed and flushed to disk on the first write after
   ``flush_every`` seconds, so a crash (SIGKILL) loses at most that much; ``tfa recover``
   rebuilds the summary of such a file.
4. Readers raise ``RecordingError`` for a missing, empty or foreign file, never a traceback.
5. Foxglove scene. Once the scenario is known (``scenario(...)``), every ``world_state`` written
   also yields a ``foxglove.SceneUpdate`` (protobuf, schema from foxglove-sdk) on topic
   ``/scene`` (``deploy.view.scene``), at most one per ``1/scene_rate_hz`` (0.1 s) slot
   of log time (longer slots above 200 robots: ``deploy.view.scene.SceneGate``), and none for a
   state of more than ``MAX_SCENE_ROBOTS`` (5000) robots. The msgpack channels are untouched;
   ``iter_messages`` yields only msgpack (protocol) channels. A scene that cannot be drawn
   (unparsable scenario, undecodable state) is skipped, never an error: the raw recording
   comes first. ``scene=False`` turns it off.
6. Live view. ``serve_live(port)`` also sends every ``world_state`` written (scene + state) to
   a Foxglove WebSocket server on localhost (``deploy.view.live``).
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import IO, Any

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from protocol.errors import ConfigError, ProtocolError, RecordingError
from protocol.messages import PROTOCOL_VERSION, WorldState
from world.scenario import Scenario, parse

MESSAGE_ENCODING = "msgpack"
MCAP_MAGIC = b"\x89MCAP0\r\n"


@dataclass(frozen=True)
class RecordedMessage:
    """One message of a recording.

    Attributes:
        topic: The Zenoh key expression it travelled on.
        tfa_type: The protocol type tag of its channel.
        log_time: Nanoseconds (recorder clock, or simulated time for ``tfa sim``).
        publish_time: Nanoseconds (sender's timestamp when known, else ``log_time``).
        data: The bytes as on the wire.
    """

    topic: str
    tfa_type: str
    log_time: int
    publish_time: int
    data: bytes


class McapRecorder:
    """Writes protocol messages to an MCAP file.

    Args:
        path: Output file; its folder must exist.
        chunk_size: Chunk size in bytes; small chunks lose less on a crash.
        flush_every: Seconds between forced flushes of the open chunk to disk.
        compression: ``"zstd"``, ``"lz4"`` or ``"none"``.
        scene: Also write the Foxglove ``/scene`` channel (rule 5).
        scene_rate_hz: Largest rate of scene updates, per second of log time.
    """

    def __init__(self, path: str | Path, chunk_size: int = 64 * 1024, flush_every: float = 0.5,
                 compression: str = "zstd", scene: bool = True,
                 scene_rate_hz: float = 10.0) -> None:
        self.path = Path(path)
        self._chunk_size = chunk_size
        self._flush_every = flush_every
        self._compression = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                             "none": CompressionType.NONE}[compression]
        self._stream: IO[bytes] | None = None
        self._writer: Writer | None = None
        self._channels: dict[tuple[str, str], int] = {}
        self._last_flush = time.monotonic()
        self.count = 0
        self._scene_on = scene
        self._scene_rate_hz = scene_rate_hz
        self._scene_gate: Any = None
        self._scene_scenario: Any = None
        self._scene_channel: int | None = None
        self._live: Any = None
        #: Scene updates written, and why scenes are off (None while they are on).
        self.scene_count = 0
        self.scene_off: str | None = None if scene else "disabled"

    def __enter__(self) -> McapRecorder:
        try:
            self._stream = open(self.path, "wb")
        except OSError as exc:
            raise RecordingError(f"cannot write {self.path}: {exc.strerror}") from None
        self._writer = Writer(self._stream, chunk_size=self._chunk_size,
                              compression=self._compression)
        self._writer.start(profile="", library="tfa-swarm")
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def close(self) -> None:
        """Finishes the file (summary, footer) and closes it; safe to call twice."""
        if self._live is not None:
            live, self._live = self._live, None
            live.close()
        writer, self._writer = self._writer, None
        stream, self._stream = self._stream, None
        try:
            if writer is not None:
                writer.finish()
        except OSError as exc:  # e.g. the disk is full: say so, and how to save what is there
            with contextlib.suppress(OSError):
                if stream is not None:
                    stream.close()
            raise RecordingError(f"cannot finish {self.path}: {exc.strerror or exc}; the file "
                                 f"is incomplete, and `tfa recover {self.path}` saves what it "
                                 "holds") from None
        if stream is not None:
            stream.close()

    def _require(self) -> Writer:
        if self._writer is None:
            raise RecordingError(f"{self.path} is not open for writing")
        return self._writer

    def metadata(self, name: str, values: dict[str, str]) -> None:
        """Adds an MCAP metadata record (string to string)."""
        self._require().add_metadata(name, {k: str(v) for k, v in values.items()})

    def scenario(self, toml_text: str, name: str, seed: int | None) -> None:
        """Adds the ``scenario`` metadata record."""
        self.metadata("scenario", {"toml": toml_text, "name": name,
                                   "seed": "" if seed is None else str(seed)})
        try:
            self._scene_scenario = parse(toml_text, f"scenario of {self.path}")
        except ConfigError as exc:
            self._scene_scenario = None
            self.scene_off = f"scenario does not parse: {exc}"
        if self._live is not None and self._scene_scenario is not None:
            self._live.set_scenario(self._scene_scenario)
        if self._scene_on and self._scene_scenario is not None:
            # Import the scene code (foxglove-sdk, scipy) now, before messages flow: a first
            # import inside write() would stall the stream (seconds on a loaded machine).
            from deploy.view import scene  # noqa: F401

    def serve_live(self, port: int | None, host: str = "127.0.0.1") -> None:
        """Also serves every ``world_state`` written over the Foxglove WebSocket (rule 6).

        Args:
            port: TCP port on ``host``; None does nothing (so ``serve_live(args.live)`` is the
                whole wiring of a ``--live`` flag), 0 lets the OS choose.
            host: Interface to bind, localhost by default.
        """
        if port is None or self._live is not None:
            return
        from deploy.view.live import LiveScene
        self._live = LiveScene(port=port, host=host, scenario=self._scene_scenario).open()

    @property
    def live_url(self) -> str | None:
        """``ws://host:port`` of the live view, or None when not serving."""
        return None if self._live is None else str(self._live.url)

    def run_info(self, source: str, swarm: str, **extra: Any) -> None:
        """Adds the ``run`` metadata record."""
        self.metadata("run", {"source": source, "swarm": swarm,
                              "protocol_version": str(PROTOCOL_VERSION),
                              **{k: str(v) for k, v in extra.items()}})

    def channel(self, topic: str, tfa_type: str, encoding: str = MESSAGE_ENCODING,
                schema_id: int = 0) -> int:
        """Returns (registering once) the channel id of ``topic`` with type ``tfa_type``."""
        key = (topic, tfa_type)
        cid = self._channels.get(key)
        if cid is None:
            cid = self._require().register_channel(topic, encoding, schema_id,
                                                   metadata={"tfa_type": tfa_type})
            self._channels[key] = cid
        return cid

    def write(self, topic: str, tfa_type: str, data: bytes, log_time: int,
              publish_time: int | None = None) -> None:
        """Writes one message.

        Args:
            topic: The key expression.
            tfa_type: The protocol type tag.
            data: Bytes as on the wire.
            log_time: Nanoseconds.
            publish_time: Nanoseconds; defaults to ``log_time``.
        """
        cid = self.channel(topic, tfa_type)
        self._require().add_message(cid, log_time, data,
                                    log_time if publish_time is None else publish_time,
                                    sequence=self.count & 0xFFFFFFFF)
        self.count += 1
        if tfa_type == "world_state" and (self._live is not None or (
                self._scene_on and self._scene_scenario is not None)):
            self._derived(data, log_time)
        now = time.monotonic()
        if now - self._last_flush >= self._flush_every and self._stream is not None:
            self.flush()
            self._last_flush = now

    def flush(self) -> None:
        """Closes the open chunk and flushes the file, so a crash now loses nothing written."""
        writer = self._require()
        if hasattr(writer, "flush"):  # mcap >= 1.2: finishes the open chunk too
            writer.flush()
        if self._stream is not None:
            self._stream.flush()

    def _derived(self, data: bytes, log_time: int) -> None:
        """The scene (rule 5) and the live view (rule 6) of one world_state."""
        try:
            state = WorldState.decode(data)
        except ProtocolError:
            return
        if self._live is not None:
            self._live.publish(state, log_time)
        if not (self._scene_on and self.scene_off is None and self._scene_scenario is not None):
            return
        from deploy.view.scene import SceneGate, encode_scene
        if self._scene_gate is None:
            self._scene_gate = SceneGate(self._scene_rate_hz)
        if not self._scene_gate.due(log_time, len(state.ids)):
            return
        payload = encode_scene(state, self._scene_scenario, log_time)
        if payload is None:
            return
        if self._scene_channel is None:
            self._scene_channel = self._scene_channel_id()
        self._require().add_message(self._scene_channel, log_time, payload, log_time,
                                    sequence=self.scene_count & 0xFFFFFFFF)
        self.scene_count += 1

    def _scene_channel_id(self) -> int:
        from deploy.view import scene as fs
        writer = self._require()
        sid = writer.register_schema(fs.SCHEMA_NAME, fs.SCHEMA_ENCODING, fs.schema_data())
        return writer.register_channel(fs.SCENE_TOPIC, fs.SCHEMA_ENCODING, sid,
                                       metadata={"derived_from": "world_state"})


def _open(path: str | Path) -> IO[bytes]:
    p = Path(path)
    if not p.is_file():
        raise RecordingError(f"recording {str(p)!r} does not exist")
    stream = open(p, "rb")  # noqa: SIM115 (closed by callers)
    head = stream.read(len(MCAP_MAGIC))
    if head != MCAP_MAGIC:
        stream.close()
        raise RecordingError(f"{p} is not an MCAP file (it does not start with the MCAP magic)")
    stream.seek(0)
    return stream


def read_metadata(path: str | Path) -> dict[str, dict[str, str]]:
    """Returns every metadata record of a recording by name."""
    with _open(path) as stream:
        try:
            return {m.name: dict(m.metadata) for m in make_reader(stream).iter_metadata()}
        except (McapError, ValueError, EOFError) as exc:
            raise RecordingError(f"{path}: cannot read metadata ({exc}); if the file was cut "
                                 f"off by a crash, rebuild it first") from None


def read_scenario(path: str | Path, meta: dict[str, dict[str, str]] | None = None,
                  why: str = "") -> Scenario:
    """The scenario a recording was made with, from its ``scenario`` metadata.

    Args:
        path: The MCAP file (for messages, and to read the metadata when ``meta`` is None).
        meta: Its metadata, if the caller has already read it.
        why: What the caller needs it for, appended to the error (e.g. "to draw it").

    Raises:
        RecordingError: when the metadata is missing or does not parse.
    """
    meta = read_metadata(path) if meta is None else meta
    toml = meta.get("scenario", {}).get("toml")
    if not toml:
        raise RecordingError(f"{path} has no scenario metadata (d_u, SR, obstacles)"
                             f"{': ' + why if why else ''}; record with 'tfa sim' or "
                             f"'tfa spawn --record'")
    try:
        return parse(toml, f"{path} (scenario metadata)")
    except ConfigError as exc:
        raise RecordingError(f"{path}: its scenario metadata does not parse: {exc}") from None


def iter_messages(path: str | Path,
                  types: Iterable[str] | None = None) -> Iterator[RecordedMessage]:
    """Yields the protocol messages of a recording in log-time order.

    Only channels with message encoding ``msgpack`` are protocol traffic; derived channels
    (the Foxglove ``/scene``) are skipped.

    Args:
        path: The MCAP file.
        types: Only channels whose ``tfa_type`` is one of these (all when None).

    Raises:
        RecordingError: for a missing, foreign or unreadable file.
    """
    wanted = None if types is None else set(types)
    with _open(path) as stream:
        try:
            for _schema, channel, message in make_reader(stream).iter_messages(log_time_order=True):
                if channel.message_encoding != MESSAGE_ENCODING:
                    continue
                kind = channel.metadata.get("tfa_type", "")
                if wanted is not None and kind not in wanted:
                    continue
                yield RecordedMessage(topic=channel.topic, tfa_type=kind,
                                      log_time=message.log_time,
                                      publish_time=message.publish_time, data=message.data)
        except (McapError, ValueError, EOFError) as exc:
            raise RecordingError(f"{path}: cannot read messages ({exc}); if the file was cut "
                                 f"off by a crash, rebuild it first") from None
