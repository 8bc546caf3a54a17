"""The live recorder: every message of a swarm, as it was on the wire, into one MCAP file.

Rules:
1. Records, never judges: payloads are written byte for byte; the channel's ``tfa_type`` comes
   from a cheap peek at the msgpack ``"type"`` tag (no validation). Bytes that are not a map with
   a known tag are still written, on a channel with ``tfa_type`` ``"invalid"``.
2. Zenoh callbacks only enqueue; one writer thread owns the ``McapRecorder`` (the file is never
   written concurrently). Nothing is dropped: the queue is unbounded.
3. Times: log time is the recorder's wall clock (ns since the Unix epoch); publish time is the
   Zenoh sample timestamp (same epoch) when the sample has one, else the log time. Chunks
   close every 0.5 s of the wall clock, so a crash loses at most about 1 s; the file is
   ``out``'s partial file until it is finished (``deploy.recording.output``).
4. Liveliness tokens (appear/vanish) become ``LivelinessEvent`` messages on the token's own key,
   ``tfa_type`` ``"liveliness"``. The world's ``WorldInfo`` is written once, on ``Keys.info``,
   and as the ``scenario`` and ``run`` metadata that ``tfa report`` reads.
5. Knows nothing of the control law or the world's physics.
"""

from __future__ import annotations

import queue
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

import msgpack
import zenoh

from deploy.recording.mcap_io import McapRecorder
from deploy.recording.output import staging_path
from protocol.errors import ConfigError, LaunchError, ProtocolError
from protocol.keys import Keys
from protocol.messages import MESSAGE_TYPES, LivelinessEvent, WorldInfo
from world.scenario import parse

INVALID = "invalid"
LIVELINESS = "liveliness"
#: Seconds between WorldInfo queries until the world answers.
INFO_RETRY = 0.5
#: Distinct problems kept for the exit report.
MAX_ERRORS = 20


def peek_type(data: bytes) -> str:
    """The ``"type"`` tag of a msgpack map, or ``"invalid"``; reads only the map's keys.

    Args:
        data: The payload as on the wire.

    Returns:
        A tag of ``protocol.messages.MESSAGE_TYPES``, or ``"invalid"`` for anything else.
    """
    try:
        unpacker = msgpack.Unpacker(raw=False, max_buffer_size=max(len(data), 1))
        unpacker.feed(data)
        for _ in range(min(unpacker.read_map_header(), 64)):
            key = unpacker.unpack()
            if key == "type":
                tag = unpacker.unpack()
                return tag if isinstance(tag, str) and tag in MESSAGE_TYPES else INVALID
            unpacker.skip()
    except Exception:  # any malformed input is simply "invalid"
        return INVALID
    return INVALID


@dataclass(frozen=True)
class _Item:
    topic: str
    data: bytes
    log_time: int
    publish_time: int
    tfa_type: str | None = None  # None: peek it in the writer thread


def _timestamp_ns(sample: zenoh.Sample, default: int) -> int:
    stamp = sample.timestamp
    if stamp is None:
        return default
    try:
        return int(stamp.get_time_as_ntp64().as_nanos())
    except Exception:
        return default


class Recorder:
    """Subscribes to ``tfa/<swarm>/**`` (data and liveliness) and writes an MCAP file.

    Args:
        out: The MCAP file to write.
        swarm: The swarm name.
        config: The Zenoh config (a client of the world's router, normally).
        live: Also serve what is recorded over the Foxglove WebSocket on this port of
            127.0.0.1 (``--live``); None for no live view.

    Raises:
        RecordingError: when ``out`` cannot be written; LaunchError when no session opens or
            the live port is taken. Either way an existing ``out`` is left as it was.
    """

    def __init__(self, out: str | Path, swarm: str, config: zenoh.Config,
                 live: int | None = None) -> None:
        self.out = Path(out)
        #: Where the file is written until it is finished (what a crash leaves).
        self.partial = staging_path(self.out)
        self._live_port = live
        self.keys = Keys(swarm)
        self._config = config
        self._queue: queue.SimpleQueue[_Item | tuple[str, dict[str, Any]] | None] = (
            queue.SimpleQueue())
        self._mcap = McapRecorder(self.out, live=live)
        self._writer = threading.Thread(target=self._write_loop, name="mcap-writer", daemon=True)
        self._session: zenoh.Session | None = None
        self._held: list[Any] = []
        self._stop = threading.Event()
        self._info_thread = threading.Thread(target=self._info_loop, name="world-info",
                                             daemon=True)
        self.info: WorldInfo | None = None
        self.written = 0
        #: Messages that could not be written (e.g. the disk is full).
        self.failed = 0
        #: The first ``MAX_ERRORS`` distinct problems met, for the exit report.
        self.errors: list[str] = []

    def __enter__(self) -> Recorder:
        # Every resource before the output: the session, then the live port, then the file
        # (written as its partial file until it is finished: an existing output is untouched
        # if any of them fails).
        try:
            self._session = zenoh.open(self._config)
        except Exception as exc:
            raise LaunchError(f"recorder: cannot open a zenoh session: {exc}") from None
        try:
            self._mcap.__enter__()
        except BaseException:
            self._session.close()
            self._session = None
            raise
        self._writer.start()
        s = self._session
        self._held.append(s.declare_subscriber(self.keys.everything, self._on_sample))
        self._held.append(s.liveliness().declare_subscriber(
            self.keys.everything, self._on_liveliness, history=True))
        self._info_thread.start()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def close(self) -> None:
        """Stops receiving, writes what is queued, and finalises the file; safe to call twice."""
        self._stop.set()
        if self._info_thread.is_alive():
            self._info_thread.join(5)
        if self._session is not None:
            for item in self._held:
                item.undeclare()
            self._held.clear()
            self._session.close()
            self._session = None
        if self._writer.is_alive():
            if self.info is None:
                self._queue.put(("run", {}))
            self._queue.put(None)
            self._writer.join()
        self._mcap.close()

    # ------------------------------------------------------------------ zenoh callbacks
    def _on_sample(self, sample: zenoh.Sample) -> None:
        now = time.time_ns()
        if sample.kind != zenoh.SampleKind.PUT:
            return
        self._queue.put(_Item(str(sample.key_expr), sample.payload.to_bytes(), now,
                              _timestamp_ns(sample, now)))

    def _on_liveliness(self, sample: zenoh.Sample) -> None:
        now = time.time_ns()
        kind = "put" if sample.kind == zenoh.SampleKind.PUT else "delete"
        key = str(sample.key_expr)
        event = LivelinessEvent(key=key, kind=kind, t=now / 1e9)
        self._queue.put(_Item(key, event.encode(), now, _timestamp_ns(sample, now), LIVELINESS))

    def _info_loop(self) -> None:
        assert self._session is not None
        session = self._session
        while not self._stop.is_set():
            try:
                replies = list(session.get(self.keys.info, timeout=1.0))
            except Exception:  # session closing under us
                return
            for reply in replies:
                if reply.ok is None:
                    continue
                data = reply.ok.payload.to_bytes()
                try:
                    info = WorldInfo.decode(data)
                except ProtocolError as exc:
                    self._error(f"WorldInfo rejected: {exc}")
                    continue
                now = time.time_ns()
                self.info = info
                self._queue.put(_Item(self.keys.info, data, now, now, WorldInfo.TYPE))
                self._queue.put(("info", {"info": info}))
                return
            self._stop.wait(INFO_RETRY)

    def _error(self, text: str) -> None:
        """Keeps ``text`` for the exit report, unless it is a repeat or ``MAX_ERRORS`` are kept
        (a full disk fails every write: the count is in ``failed``, the list stays short)."""
        if len(self.errors) < MAX_ERRORS and text not in self.errors:
            self.errors.append(text)

    # ------------------------------------------------------------------ writer thread
    def _write_loop(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            try:
                if isinstance(item, _Item):
                    kind = item.tfa_type or peek_type(item.data)
                    self._mcap.write(item.topic, kind, item.data, item.log_time,
                                     item.publish_time)
                    self.written += 1
                else:
                    self._write_metadata(*item)
            except Exception as exc:  # keep writing the rest; report at the end
                if isinstance(item, _Item):
                    self.failed += 1
                self._error(f"{type(exc).__name__}: {exc}")

    def _write_metadata(self, what: str, values: dict[str, Any]) -> None:
        swarm = self.keys.swarm
        if what == "run":  # no WorldInfo arrived: the run, without a scenario
            self._mcap.run_info("spawn", swarm, scenario="missing")
            return
        info: WorldInfo = values["info"]
        try:
            scen = parse(info.scenario, f"WorldInfo of swarm {swarm!r}")
            name, seed = scen.name, int(scen.scenario.seed)
        except ConfigError as exc:
            self._error(f"world scenario does not parse: {exc}")
            name, seed = "unknown", None
        self._mcap.scenario(info.scenario, name, seed)
        self._mcap.run_info("spawn", swarm, n=len(info.ids), tick=info.tick,
                            started_unix_ns=time.time_ns())
