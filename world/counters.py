"""Rejection and traffic counters of the world service, and their wire form.

Rules:
1. Thread-safe: Zenoh callbacks on several threads count concurrently.
2. Rejections are counted by ``ProtocolError.reason`` (``protocol.validate.REASONS``) and by the
   channel they came in on (``cmd``, ``sense``, ``alive``, ``info``, ``stats``); traffic by name
   (``commands``, ``served``...).
3. Logging is rate-limited: at most one line per reason per ``log_every`` seconds, carrying
   how many rejections that line stands for; nothing is lost from the counts.
4. The stats reply (``tfa/<swarm>/world/stats``) is one msgpack map, see ``encode_stats``.
   No Zenoh here; the clock (``time.monotonic`` unless given) only paces the log.
"""

from __future__ import annotations

import sys
import threading
import time
from collections import Counter
from collections.abc import Callable
from typing import Any, TextIO

import msgpack

from protocol.errors import ProtocolError
from protocol.messages import PROTOCOL_VERSION
from protocol.validate import is_exactly, shown

STATS_TYPE = "world_stats"


class Counters:
    """Counts rejections and traffic; logs rejections at a bounded rate.

    Args:
        log: Where rejection lines go (stderr by default).
        log_every: Seconds between two log lines of the same reason.
        clock: Monotonic seconds (for the rate limit only).
    """

    def __init__(self, log: TextIO | None = None, log_every: float = 1.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self._clock = clock
        self._lock = threading.Lock()
        self._rejected: Counter[str] = Counter()
        self._traffic: Counter[str] = Counter()
        self._log = log or sys.stderr
        self._log_every = log_every
        self._last_log: dict[str, float] = {}
        self._unlogged: Counter[str] = Counter()

    def count(self, name: str, k: int = 1) -> None:
        """Adds ``k`` to the traffic counter ``name``."""
        with self._lock:
            self._traffic[name] += k

    def reject(self, channel: str, error: ProtocolError, key: str = "") -> bool:
        """Counts one rejected message and logs it unless its reason was logged just now.

        Args:
            channel: ``"cmd"``, ``"sense"``, ``"alive"``, ``"info"`` or ``"stats"`` (what kind
                of input it was).
            error: The rejection.
            key: The key expression it came on, for the log line.

        Returns:
            True when this rejection was logged (False: only counted).
        """
        now = self._clock()
        name = f"{channel}/{error.reason}"
        with self._lock:
            self._rejected[name] += 1
            last = self._last_log.get(name)
            if last is not None and now - last < self._log_every:
                self._unlogged[name] += 1
                return False
            self._last_log[name] = now
            extra, self._unlogged[name] = self._unlogged[name], 0
        more = f" (+{extra} more since last line)" if extra else ""
        print(f"world: rejected {channel} on {key or '?'}: {error}{more}", file=self._log,
              flush=True)
        return True

    def snapshot(self) -> dict[str, Any]:
        """``{"rejected": {"cmd/bad-version": 2, ...}, "traffic": {...}, "rejected_total": k}``."""
        with self._lock:
            rejected = dict(sorted(self._rejected.items()))
            traffic = dict(sorted(self._traffic.items()))
        return {"rejected": rejected, "traffic": traffic,
                "rejected_total": sum(rejected.values())}

    def summary(self) -> str:
        """One line: traffic counts, then rejections by reason."""
        snap = self.snapshot()
        traffic = " ".join(f"{k}={v}" for k, v in snap["traffic"].items()) or "none"
        rejected = " ".join(f"{k}={v}" for k, v in snap["rejected"].items()) or "none"
        return f"traffic: {traffic}; rejected ({snap['rejected_total']}): {rejected}"


def encode_stats(snapshot: dict[str, Any], extra: dict[str, Any]) -> bytes:
    """The stats reply: ``{"type": "world_stats", "v": 1, **snapshot, **extra}`` in msgpack."""
    data: bytes = msgpack.packb({"type": STATS_TYPE, "v": PROTOCOL_VERSION, **snapshot, **extra},
                                use_bin_type=True)
    return data


def decode_stats(payload: bytes) -> dict[str, Any]:
    """Parses a stats reply.

    Raises:
        ProtocolError: if it is not a world_stats map of this protocol version.
    """
    try:
        data = msgpack.unpackb(bytes(payload), raw=False)
    except Exception as exc:
        raise ProtocolError("not-msgpack", f"{type(exc).__name__}: {exc}") from None
    if type(data) is not dict or not is_exactly(data.get("type"), STATS_TYPE):
        raise ProtocolError("bad-type", "not a world_stats map")
    if not is_exactly(data.get("v"), PROTOCOL_VERSION):  # True and 1.0 are not 1
        raise ProtocolError("bad-version", f"version {shown(data.get('v'))}")
    return data
