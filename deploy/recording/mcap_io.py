"""MCAP recordings: the one writer and the one reader every command uses.

Rules:
1. Channels carry protocol messages exactly as they are on the wire: message encoding
   ``msgpack``, no schema, topic = the Zenoh key expression, channel metadata ``tfa_type`` =
   the message's type tag (``world_state``, ``command``, ...).
2. The scenario goes in as MCAP metadata ``scenario`` (``toml``, ``name``, ``seed``); the run
   as metadata ``run`` (``source``: ``sim`` or ``spawn``, ``swarm``, ``protocol_version``).
3. Writers are context managers and always ``finish()`` the file, written as its partial file
   and renamed into place when finished (``deploy.recording.output``; an exception other than
   Ctrl-C discards it). Summary: every index and statistic, no summary offsets (``new_writer``).
   Chunks are small (64 KiB by default) and also closed every ``flush_every`` seconds: of the
   wall clock for live traffic, so a crash (SIGKILL) loses at most that much (``tfa recover``
   rebuilds the summary of the partial file); of log time for ``tfa sim``, so the bytes of a
   file depend only on what is written.
4. Readers raise ``RecordingError`` for a missing, empty or foreign file, never a traceback.
5. Derived channels (``deploy.recording.derived``): every ``world_state`` also yields a JSON
   ``/world_state`` and every ``command`` a JSON ``/commands`` (``deploy.view.json_channels``),
   which Foxglove decodes; once the scenario is known (``scenario(...)``), world states also
   yield a ``foxglove.SceneUpdate`` on ``/scene`` (``deploy.view.scene``), rate-limited. The
   msgpack channels are untouched; ``iter_messages`` yields only msgpack (protocol) channels.
   What cannot be derived (unparsable scenario, undecodable state) is skipped, never an error:
   the raw recording comes first. ``scene=False`` turns the scene off.
6. Live view. ``live=port`` (or ``serve_live(port)``) also sends every ``world_state`` written
   (scene + state) to a Foxglove WebSocket server on localhost (``deploy.view.live``).
7. Log times are nanoseconds since the Unix epoch. Sequence numbers count each channel's
   messages from 0, so a gap on a channel is a lost message.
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

from deploy.recording.derived import DerivedChannels
from deploy.recording.output import commit, discard, open_partial, staging_path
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
        log_time: Nanoseconds since the Unix epoch (the recorder's wall clock; for ``tfa sim``,
            its start plus world time).
        publish_time: Nanoseconds (sender's timestamp when known, else ``log_time``).
        data: The bytes as on the wire.
    """

    topic: str
    tfa_type: str
    log_time: int
    publish_time: int
    data: bytes


def new_writer(stream: IO[bytes], chunk_size: int = 64 * 1024,
               compression: CompressionType = CompressionType.ZSTD) -> Writer:
    """The one MCAP ``Writer`` configuration (rule 3): every index and statistic, no summary
    offsets.

    The mcap package writes a summary offset for every index group, even an empty one (a file
    without attachments gets an offset to an empty AttachmentIndex group), which MCAP validators
    such as ``pymcap-cli doctor`` refuse. Summary offsets are optional; readers find the same
    records by reading the summary section.
    """
    return Writer(stream, chunk_size=chunk_size, compression=compression,
                  use_summary_offsets=False)


class McapRecorder:
    """Writes protocol messages to an MCAP file.

    Args:
        path: Output file; its folder must exist. It is written as ``path``'s partial file and
            renamed into place when finished (``deploy.recording.output``).
        chunk_size: Chunk size in bytes; small chunks lose less on a crash.
        flush_every: Seconds between forced closes of the open chunk (None: on size only).
        flush_clock: ``"wall"``: seconds of the wall clock, a bound on what a crash loses;
            ``"log"``: seconds of log time, so the file's bytes depend only on what is written.
        compression: ``"zstd"``, ``"lz4"`` or ``"none"``.
        scene: Also write the Foxglove ``/scene`` channel (rule 5).
        scene_rate_hz: Largest rate of scene updates, per second of log time.
        live: Serve the live view on this port of 127.0.0.1 (rule 6), bound before the file is
            opened; None: no live view (``serve_live`` can start one later).
    """

    def __init__(self, path: str | Path, chunk_size: int = 64 * 1024,
                 flush_every: float | None = 0.5, flush_clock: str = "wall",
                 compression: str = "zstd", scene: bool = True,
                 scene_rate_hz: float = 10.0, live: int | None = None) -> None:
        self.path = Path(path)
        self._chunk_size = chunk_size
        self._flush_ns = None if flush_every is None else round(flush_every * 1e9)
        if flush_clock not in ("wall", "log"):
            raise ValueError(f"flush_clock must be 'wall' or 'log', got {flush_clock!r}")
        self._wall_flush = flush_clock == "wall"
        self._compression = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                             "none": CompressionType.NONE}[compression]
        self._stream: IO[bytes] | None = None
        self._writer: Writer | None = None
        self._channels: dict[tuple[str, str], int] = {}
        self._sequence: dict[int, int] = {}
        self._last_flush: int | None = None
        self.count = 0
        self._scene_on = scene
        self._scene_rate_hz = scene_rate_hz
        self._derived: DerivedChannels | None = None
        self._live_port = live
        self._live: Any = None
        #: Why scenes are off (None while they are on).
        self.scene_off: str | None = None if scene else "disabled"

    @property
    def partial(self) -> Path:
        """Where the file is written until it is finished."""
        return staging_path(self.path)

    @property
    def scene_count(self) -> int:
        """Scene updates written."""
        return 0 if self._derived is None else self._derived.scene_count

    def __enter__(self) -> McapRecorder:
        self.serve_live(self._live_port)  # the port first: a busy one leaves no file behind
        try:
            self._stream = open_partial(self.path)
        except BaseException:
            self._close_live()
            raise
        self._writer = new_writer(self._stream, self._chunk_size, self._compression)
        self._writer.start(profile="", library="tfa-swarm")
        self._derived = DerivedChannels(self._writer, self._add, self._scene_on,
                                        self._scene_rate_hz)
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if exc_type is None or (issubclass(exc_type, KeyboardInterrupt) and self.count):
            self.close()  # stopped by the user: the file holds the run up to the stop
        else:
            self.abort()  # an error, or Ctrl-C before any message: the old file stays

    def _close_live(self) -> None:
        if self._live is not None:
            live, self._live = self._live, None
            live.close()

    def close(self) -> None:
        """Finishes the file (summary, footer), closes it and renames it into place; safe to
        call twice."""
        self._close_live()
        writer, self._writer = self._writer, None
        stream, self._stream = self._stream, None
        if stream is None:
            return
        try:
            if writer is not None:
                writer.finish()
            stream.close()
        except OSError as exc:  # e.g. the disk is full: say so, and how to save what is there
            with contextlib.suppress(OSError):
                stream.close()
            raise RecordingError(f"cannot finish {self.path}: {exc.strerror or exc}; "
                                 f"{self.partial} is incomplete, and `tfa recover "
                                 f"{self.partial} {self.path}` saves what it holds") from None
        commit(self.path)

    def abort(self) -> None:
        """Closes without finishing and removes the partial file: ``path`` is left as it was."""
        self._close_live()
        self._writer = None
        stream, self._stream = self._stream, None
        if stream is not None:
            with contextlib.suppress(OSError):
                stream.close()
            discard(self.path)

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
            parsed: Scenario | None = parse(toml_text, f"scenario of {self.path}")
        except ConfigError as exc:
            parsed = None
            self.scene_off = f"scenario does not parse: {exc}"
        if self._derived is not None and self.scene_off is None:
            self._derived.scenario = parsed
        if self._live is not None and parsed is not None:
            self._live.set_scenario(parsed)
        if self._scene_on and parsed is not None:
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
        scen = None if self._derived is None else self._derived.scenario
        self._live = LiveScene(port=port, host=host, scenario=scen).open()

    @property
    def live(self) -> Any:
        """The ``deploy.view.live.LiveScene`` being served, or None."""
        return self._live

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

    def _add(self, cid: int, log_time: int, data: bytes,
             publish_time: int | None = None) -> None:
        """Writes one message with its channel's next sequence number (rule 7)."""
        seq = self._sequence.get(cid, 0)
        self._sequence[cid] = seq + 1
        self._require().add_message(cid, log_time, data,
                                    log_time if publish_time is None else publish_time,
                                    sequence=seq & 0xFFFFFFFF)

    def write(self, topic: str, tfa_type: str, data: bytes, log_time: int,
              publish_time: int | None = None) -> None:
        """Writes one message, and the derived channels of it (rule 5).

        Args:
            topic: The key expression.
            tfa_type: The protocol type tag.
            data: Bytes as on the wire.
            log_time: Nanoseconds since the Unix epoch.
            publish_time: Nanoseconds; defaults to ``log_time``.
        """
        self._add(self.channel(topic, tfa_type), log_time, data, publish_time)
        self.count += 1
        if tfa_type == "world_state":
            try:
                state = WorldState.decode(data)
            except ProtocolError:
                state = None
            if state is not None:
                if self._live is not None:
                    self._live.publish(state, log_time)
                if self._derived is not None:
                    self._derived.world_state(state, log_time)
        elif tfa_type == "command" and self._derived is not None:
            self._derived.command(data, log_time)
        if self._flush_ns is not None and self._stream is not None:
            now = time.monotonic_ns() if self._wall_flush else int(log_time)
            if self._last_flush is None:
                self._last_flush = now
            elif now - self._last_flush >= self._flush_ns:
                self.flush()
                self._last_flush = now

    def flush(self) -> None:
        """Closes the open chunk and flushes the file, so a crash now loses nothing written."""
        writer = self._require()
        if hasattr(writer, "flush"):  # mcap >= 1.2: finishes the open chunk too
            writer.flush()
        if self._stream is not None:
            self._stream.flush()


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
