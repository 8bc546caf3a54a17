"""Rebuilding an MCAP file cut off by a crash: keep every complete record, write a proper file.

Rules:
1. It owns the repair of MCAP files; it must not know what the messages mean (any schema, any
   encoding, any channel is copied as it is, byte for byte).
2. Framing first: records are walked by their ``(opcode, length)`` prefix and the readable part
   ends before the first record that runs past the end of the file (or at ``DataEnd``, after
   which only the summary follows). mcap's ``StreamReader`` (with CRC checks) then reads that
   part; a chunk that fails to decompress or to match its CRC ends the readable part too, so a
   damaged tail is dropped cleanly, never half-copied.
3. The output is a new, complete file (header, schemas, channels, messages, metadata,
   attachments, then a summary with statistics and indexes) written by mcap's ``Writer``.
   Messages keep their log time, publish time, sequence and bytes.
4. User errors (missing, foreign or empty input, output equal to the input, a partial output
   left by a killed run) raise ``RecordingError``.
5. The output is written as its partial file and renamed into place once finished
   (``deploy.recording.output``): an existing output is replaced atomically, never half-written.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import IO

from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType

from deploy.recording.mcap_io import new_writer
from deploy.recording.output import commit, discard, open_partial, partial_path, staging_path
from protocol.errors import RecordingError

MAGIC = b"\x89MCAP0\r\n"
_PREFIX = struct.Struct("<BQ")


@dataclass(frozen=True)
class RecoverResult:
    """What a recovery kept.

    Attributes:
        messages: Messages written to the output.
        channels: Channels written.
        schemas: Schemas written.
        metadata: Metadata records written.
        attachments: Attachments written.
        first_log_time: Smallest message log time, ns (None without messages).
        last_log_time: Largest message log time, ns (None without messages).
        bytes_total: Size of the input, bytes.
        bytes_used: Bytes of the input that were read as complete records.
        complete: True when the input already had its data end (it was not cut off).
        stop_reason: Why reading stopped before the end, or "" when it did not.
    """

    messages: int
    channels: int
    schemas: int
    metadata: int
    attachments: int
    first_log_time: int | None
    last_log_time: int | None
    bytes_total: int
    bytes_used: int
    complete: bool
    stop_reason: str


class _Prefix:
    """A read-only view of the first ``end`` bytes of a stream (so the reader stops there)."""

    def __init__(self, stream: IO[bytes], end: int) -> None:
        self._stream = stream
        self._end = end

    def read(self, size: int = -1) -> bytes:
        left = self._end - self._stream.tell()
        if left <= 0:
            return b""
        return self._stream.read(left if size is None or size < 0 else min(size, left))

    def tell(self) -> int:
        return self._stream.tell()


def complete_prefix(stream: IO[bytes], size: int) -> tuple[int, bool, str]:
    """Finds the end of the last complete record of the data section (rule 2).

    Args:
        stream: The input, positioned anywhere; it is left at offset 0.
        size: Its size in bytes.

    Returns:
        ``(end, complete, reason)``: offset where complete records end, whether a ``DataEnd``
        record was reached, and why the walk stopped short ("" when it reached DataEnd).
    """
    offset = len(MAGIC)
    reason = ""
    complete = False
    while True:
        if offset + _PREFIX.size > size:
            reason = (f"file ends at byte {offset} without a data end record" if offset == size
                      else f"record header cut off at byte {offset}")
            break
        stream.seek(offset)
        opcode, length = _PREFIX.unpack(stream.read(_PREFIX.size))
        end = offset + _PREFIX.size + length
        if end > size:
            try:
                name = Opcode(opcode).name
            except ValueError:
                name = f"opcode {opcode:#x}"
            reason = (f"{name} record at byte {offset} needs {length} bytes, only "
                      f"{size - offset - _PREFIX.size} were written")
            break
        if opcode in (Opcode.DATA_END, Opcode.FOOTER):
            complete = True
            break
        offset = end
    stream.seek(0)
    return offset, complete, reason


def recover(src: str | Path, dst: str | Path, *, chunk_size: int = 256 * 1024,
            progress: Callable[[int, int], None] | None = None) -> RecoverResult:
    """Copies every complete record of ``src`` into a new, complete MCAP file ``dst``.

    Args:
        src: The broken (or intact) recording.
        dst: The file to write.
        chunk_size: Chunk size of the output, bytes.
        progress: Called with ``(bytes_read, bytes_to_read)`` as records are copied.

    Raises:
        RecordingError: for a missing, empty or foreign input, or an output that cannot be
            written (rule 4).
    """
    src, dst = Path(src), Path(dst)
    if not src.is_file():
        raise RecordingError(f"recording {str(src)!r} does not exist")
    if dst.exists() and src.resolve() == dst.resolve():
        raise RecordingError(f"{dst} is the input itself: write the rebuilt file elsewhere")
    size = src.stat().st_size
    with open(src, "rb") as stream:
        if stream.read(len(MAGIC)) != MAGIC:
            raise RecordingError(f"{src} is not an MCAP file (it does not start with the "
                                 f"MCAP magic)" if size else f"{src} is empty")
        end, complete, reason = complete_prefix(stream, size)
        # `tfa recover run.part.mcap run.mcap` reads dst's own partial file: write beside it.
        via = partial_path(dst) if partial_path(dst).resolve() == src.resolve() else dst
        out = open_partial(via)
        try:
            counts, times, used, stop = _copy(stream, end, out, chunk_size, progress)
        except BaseException:
            out.close()
            discard(via)
            raise
        out.close()
        commit(dst, staging_path(via))
    return RecoverResult(
        messages=counts["message"], channels=counts["channel"], schemas=counts["schema"],
        metadata=counts["metadata"], attachments=counts["attachment"],
        first_log_time=times[0], last_log_time=times[1], bytes_total=size,
        bytes_used=used, complete=complete and not stop, stop_reason=stop or reason)


def _copy(stream: IO[bytes], end: int, out: IO[bytes], chunk_size: int,
          progress: Callable[[int, int], None] | None
          ) -> tuple[dict[str, int], tuple[int | None, int | None], int, str]:
    reader = StreamReader(_Prefix(stream, end), validate_crcs=True)  # type: ignore[arg-type]
    writer = new_writer(out, chunk_size, CompressionType.ZSTD)
    schema_ids: dict[int, int] = {0: 0}
    channel_ids: dict[int, int] = {}
    counts = dict.fromkeys(("message", "channel", "schema", "metadata", "attachment"), 0)
    first: int | None = None
    last: int | None = None
    started = False
    stop = ""
    used = len(MAGIC)
    records = reader.records
    while True:
        try:
            record = next(records)
        except StopIteration:
            break
        except (McapError, ValueError, struct.error, EOFError) as exc:
            # The end of the complete prefix (EndOfFile), or a damaged chunk: stop here.
            if stream.tell() < end:
                stop = f"damaged record near byte {used}: {type(exc).__name__}: {exc}"
            break
        except Exception as exc:  # zstd/lz4 raise their own error types on a damaged chunk
            stop = f"damaged chunk near byte {used}: {type(exc).__name__}: {exc}"
            break
        used = stream.tell()
        if isinstance(record, Header):
            writer.start(profile=record.profile, library=record.library or "tfa-swarm")
            started = True
            continue
        if not started:
            writer.start(profile="", library="tfa-swarm recover")
            started = True
        if isinstance(record, Schema):
            if record.id not in schema_ids:
                schema_ids[record.id] = writer.register_schema(record.name, record.encoding,
                                                               record.data)
                counts["schema"] += 1
        elif isinstance(record, Channel):
            if record.id not in channel_ids and record.schema_id in schema_ids:
                channel_ids[record.id] = writer.register_channel(
                    record.topic, record.message_encoding, schema_ids[record.schema_id],
                    metadata=dict(record.metadata))
                counts["channel"] += 1
        elif isinstance(record, Message):
            cid = channel_ids.get(record.channel_id)
            if cid is None:
                continue  # its channel record was lost: nothing can decode it
            writer.add_message(cid, record.log_time, record.data, record.publish_time,
                               sequence=record.sequence)
            counts["message"] += 1
            first = record.log_time if first is None else min(first, record.log_time)
            last = record.log_time if last is None else max(last, record.log_time)
        elif isinstance(record, Metadata):
            writer.add_metadata(record.name, dict(record.metadata))
            counts["metadata"] += 1
        elif isinstance(record, Attachment):
            writer.add_attachment(record.create_time, record.log_time, record.name,
                                  record.media_type, record.data)
            counts["attachment"] += 1
        if progress is not None:
            progress(used, end)
    if not started:
        writer.start(profile="", library="tfa-swarm recover")
    writer.finish()
    if progress is not None:
        progress(end, end)
    return counts, (first, last), min(used, end), stop
