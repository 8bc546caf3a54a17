"""Sense replies computed once per physics tick and served from their encoded bytes.

Rules:
1. The world's state changes only on its physics tick, so what the robots sense is computed
   once per tick, vectorised over blocks of ``BLOCK`` robots (all of a swarm of up to BLOCK):
   one index query (``SpatialIndex.within_all``, so the one candidates pipeline of
   ``world.sensing`` and its SR rule), one ``obstacle_points`` call, one subtraction for the
   target, on the first query of the tick that needs the block. Each robot's reply is encoded
   on its first query of the tick and kept as bytes.
   ``prepare`` does the same ahead of the queries, for the robots the caller names (the
   world: those served in its two previous ticks), in one warm pass on the physics thread.
2. Only the ``seq`` differs between two queries of one robot within a tick. A reply map is
   written ``type, v, id, seq, t, ...`` (``protocol/README.md`` section 3), so its bytes are
   kept as the part before seq's value (``reply_head``, cut once per robot from
   ``SenseReply.encode`` itself) and the part after it (``reply_tail``, the fields in
   ``SenseReply.to_map``'s order), and a query's reply is ``head + msgpack(seq) + tail``:
   byte for byte what ``SenseReply.encode`` gives with that seq (``tests/test_world_replies``).
   ``exchange_bytes`` splices a ``SenseExchange`` the same way.
3. This is the path of an exact sensor and a version-1 reply only; the world keeps its
   per-query path for a sensor model that draws from its generator (its draws follow the query
   order) and for velocity requests (``world.core``).
4. Pure: no clock, no RNG, no I/O, no lock (the caller holds the world's).
"""

from __future__ import annotations

import functools
from collections.abc import Iterable
from dataclasses import dataclass

import msgpack
import numpy as np
from numpy.typing import NDArray

from agents.vec import norm
from protocol.messages import MAX_OBSTACLES, MAX_SENSED, SenseReply
from protocol.validate import points_to_bin
from world.sensing import SpatialIndex, obstacle_points

_SEQ_KEY = msgpack.packb("seq")
#: What a ``SenseExchange`` map holds before its request: 4 keys, type, then the v key.
_EXCHANGE_HEAD = b"\x84" + msgpack.packb("type") + msgpack.packb("sense_exchange") + \
    msgpack.packb("v")
_REQUEST_KEY = msgpack.packb("request")
_REPLY_KEY = msgpack.packb("reply")
_T_KEY, _NEIGHBOURS_KEY, _OBSTACLES_KEY, _TARGET_KEY = (
    msgpack.packb(k) for k in ("t", "neighbours", "obstacles", "target"))
#: Robots sensed in one block by ``TickReplies`` (its padded arrays are BLOCK × K).
BLOCK = 256


def split_at_seq(reply: bytes, robot_id: int) -> tuple[bytes, bytes]:
    """Splits an encoded reply of seq 0 around its seq value (rule 2).

    Args:
        reply: ``SenseReply(id=robot_id, seq=0, ...).encode()``.
        robot_id: Its id.

    Returns:
        ``(head, tail)`` with ``reply == head + msgpack.packb(0) + tail``.
    """
    head_len = (1 + len(msgpack.packb("type")) + len(msgpack.packb(SenseReply.TYPE))
                + len(msgpack.packb("v")) + 1 + len(msgpack.packb("id"))
                + len(msgpack.packb(robot_id)) + len(_SEQ_KEY))
    head = reply[:head_len]
    if not head.endswith(_SEQ_KEY) or reply[head_len] != 0:
        raise ValueError("not an encoded sense reply of seq 0 in the protocol's field order")
    return head, reply[head_len + 1:]


@functools.lru_cache(maxsize=1 << 16)
def reply_head(robot_id: int, with_target: bool) -> bytes:
    """What every version-1 reply of ``robot_id`` holds before its seq value (rule 2): the
    map header, type, v, id and the seq key, cut from ``SenseReply.encode`` itself."""
    probe = SenseReply(id=robot_id, seq=0, t=0.0, target=(0.0, 0.0) if with_target else None)
    return split_at_seq(probe.encode(), robot_id)[0]


def reply_tail(t_field: bytes, neighbours: NDArray[np.float64], obstacles: NDArray[np.float64],
               target: tuple[float, float] | None) -> bytes:
    """What a version-1 reply holds after its seq value, in ``SenseReply.to_map``'s order.

    Args:
        t_field: ``msgpack("t") + msgpack(t)``, the same for every reply of a tick.
        neighbours: Shape ``(k, 2)``, at most ``MAX_SENSED`` rows.
        obstacles: Shape ``(m, 2)``, at most ``MAX_OBSTACLES`` rows.
        target: The relative target, or None.
    """
    parts = [t_field, _NEIGHBOURS_KEY, msgpack.packb(points_to_bin(neighbours)),
             _OBSTACLES_KEY, msgpack.packb(points_to_bin(obstacles))]
    if target is not None:
        parts += [_TARGET_KEY, msgpack.packb([target[0], target[1]])]
    return b"".join(parts)


def exchange_bytes(request: bytes, reply: bytes, version: int) -> bytes:
    """``SenseExchange(request, reply).encode()`` from the two messages' encoded bytes.

    Args:
        request: ``SenseRequest.encode()`` of the request answered.
        reply: The encoded reply sent.
        version: The exchange's version: the larger of the two messages' versions.
    """
    return b"".join((_EXCHANGE_HEAD, msgpack.packb(version), _REQUEST_KEY, request,
                     _REPLY_KEY, reply))


def nearest_rows(points: NDArray[np.float64], limit: int) -> NDArray[np.float64]:
    """The ``limit`` rows nearest the origin, in their original order (all when fewer).

    A reply may hold at most ``MAX_SENSED`` neighbours and ``MAX_OBSTACLES`` obstacle points;
    in a denser crowd the world keeps the nearest rather than send an invalid message.

    Args:
        points: Shape ``(k, 2)``, compass frame.
        limit: Largest number of rows to keep.
    """
    if len(points) <= limit:
        return points
    keep = np.sort(np.argsort(norm(points), kind="stable")[:limit])
    return points[keep]


@dataclass(frozen=True)
class _Block:
    """What the robots of one block sense (``TickReplies._block``); row j is robot
    ``block * BLOCK + j``, neighbours ``neighbours[offsets[j]:offsets[j + 1]]`` (rows in
    increasing body index), units, compass frames."""

    neighbours: NDArray[np.float64]
    offsets: list[int]
    obs: NDArray[np.float64]
    obs_valid: NDArray[np.bool_]
    target: NDArray[np.float64] | None


class TickReplies:
    """Every robot's exact version-1 reply for one physics tick (rules 1 and 2).

    Args:
        index: The tick's spatial index (every body's position; the present ones sensed).
        t: The tick's world time, s.
        sr: Sensing range, units.
        obstacles: Shape ``(m, 3)`` discs, world frame.
        target: Shape ``(2,)`` world-frame target, or None.
    """

    def __init__(self, index: SpatialIndex, t: float, sr: float,
                 obstacles: NDArray[np.float64], target: NDArray[np.float64] | None) -> None:
        self._index, self._sr, self._discs = index, sr, obstacles
        n = len(index.positions)
        self._target = None if target is None else np.asarray(target, np.float64)
        self._blocks: dict[int, _Block] = {}
        self._tails: list[bytes | None] = [None] * n
        #: Robots whose reply was asked for this tick (``reply``; ``prepare`` adds none).
        self.served: set[int] = set()
        self._t_field = _T_KEY + msgpack.packb(float(t))

    def _block(self, i: int) -> _Block:
        """The sensing of robot ``i``'s block of ``BLOCK`` robots, computed on its first use:
        a tick costs what its queries need (a large world queried by few robots stays cheap),
        and a dense crowd's padded (rows, K, 2) arrays stay small."""
        k = i // BLOCK
        block = self._blocks.get(k)
        if block is None:
            pos = self._index.positions
            rows = np.arange(k * BLOCK, min(len(pos), (k + 1) * BLOCK))
            _, cand = self._index.within_all(self._sr, rows)
            offsets = np.concatenate([[0], np.cumsum(cand.valid.sum(axis=1))]).tolist()
            obs, obs_valid = obstacle_points(pos[rows], self._discs, self._sr)
            target = None if self._target is None else self._target - pos[rows]
            block = self._blocks[k] = _Block(cand.rel[cand.valid], offsets, obs, obs_valid,
                                             target)
        return block

    def sensed(self, i: int) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                      NDArray[np.float64] | None]:
        """What robot ``i`` senses: as ``world.sensing.sense_one`` on the tick's index."""
        b, j = self._block(i), i % BLOCK
        target = None if b.target is None else b.target[j]
        return b.neighbours[b.offsets[j]:b.offsets[j + 1]], b.obs[j][b.obs_valid[j]], target

    def _tail(self, i: int) -> bytes:
        tail = self._tails[i]
        if tail is None:
            nb, ob, tg = self.sensed(i)
            tail = self._tails[i] = reply_tail(
                self._t_field, nearest_rows(nb, MAX_SENSED), nearest_rows(ob, MAX_OBSTACLES),
                None if tg is None else (float(tg[0]), float(tg[1])))
        return tail

    def prepare(self, robots: Iterable[int]) -> None:
        """Builds the replies of ``robots`` (indices) now, before their queries (rule 1)."""
        for i in robots:
            self._tail(i)

    def reply(self, i: int, seq: int) -> bytes:
        """The encoded reply of robot ``i`` to a query of ``seq``, noted as served."""
        self.served.add(i)
        return self.encoded(i, seq)

    def encoded(self, i: int, seq: int) -> bytes:
        """The encoded reply of robot ``i`` to a query of ``seq`` (not noted as served)."""
        return b"".join((reply_head(i, self._target is not None), msgpack.packb(seq),
                         self._tail(i)))
