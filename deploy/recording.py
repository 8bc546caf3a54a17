"""MCAP recordings: the one writer and the one reader every command uses.

Rules:
1. Channels carry protocol messages exactly as they are on the wire: message encoding
   ``msgpack``, no schema, topic = the Zenoh key expression, channel metadata ``tfa_type`` =
   the message's type tag (``world_state``, ``command``, ...).
2. The scenario goes in as MCAP metadata ``scenario`` (``toml``, ``name``, ``seed``); the run
   as metadata ``run`` (``source``: ``sim`` or ``spawn``, ``swarm``, ``protocol_version``).
3. Writers are context managers and always ``finish()`` the file; chunks are small (64 KiB by
   default) and flushed every ``flush_every`` seconds so a crash loses little.
4. Readers raise ``RecordingError`` for a missing, empty or foreign file, never a traceback.
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import IO, Any

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from protocol.errors import RecordingError
from protocol.messages import PROTOCOL_VERSION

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
    """

    def __init__(self, path: str | Path, chunk_size: int = 64 * 1024, flush_every: float = 0.5,
                 compression: str = "zstd") -> None:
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
        if self._writer is not None:
            self._writer.finish()
            self._writer = None
        if self._stream is not None:
            self._stream.close()
            self._stream = None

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
        now = time.monotonic()
        if now - self._last_flush >= self._flush_every and self._stream is not None:
            self._stream.flush()
            self._last_flush = now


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


def iter_messages(path: str | Path,
                  types: Iterable[str] | None = None) -> Iterator[RecordedMessage]:
    """Yields the messages of a recording in log-time order.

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
                kind = channel.metadata.get("tfa_type", "")
                if wanted is not None and kind not in wanted:
                    continue
                yield RecordedMessage(topic=channel.topic, tfa_type=kind,
                                      log_time=message.log_time,
                                      publish_time=message.publish_time, data=message.data)
        except (McapError, ValueError, EOFError) as exc:
            raise RecordingError(f"{path}: cannot read messages ({exc}); if the file was cut "
                                 f"off by a crash, rebuild it first") from None
