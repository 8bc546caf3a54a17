"""Sense replies computed once per physics tick and served from their encoded bytes.

Rules:
1. The world's state changes only on its physics tick, so what every robot senses is computed
   once per tick, for all robots at once: one tree query (``SpatialIndex.within_all``, so the
   one candidates pipeline of ``world.sensing`` and its SR rule), one ``obstacle_points`` call,
   one subtraction for the target. Each robot's reply is encoded on its first query of the
   tick and kept as bytes.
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
        self.t = t
        pos = index.positions
        n = len(pos)
        flat, counts = [], []
        for start in range(0, n, BLOCK):  # in blocks: a dense crowd's (rows, K, 2) stays small
            _, cand = index.within_all(sr, np.arange(start, min(n, start + BLOCK)))
            flat.append(cand.rel[cand.valid])  # row by row, each in increasing body index
            counts.append(cand.valid.sum(axis=1))
        self._nb = np.concatenate(flat) if flat else np.zeros((0, 2))
        self._offsets = np.concatenate([[0], np.cumsum(np.concatenate(counts))]).tolist() \
            if counts else [0]
        self._obs, self._obs_valid = obstacle_points(pos, obstacles, sr)
        self._target = None if target is None else np.asarray(target, np.float64) - pos
        self._tails: list[bytes | None] = [None] * n
        self._t_field = _T_KEY + msgpack.packb(float(t))

    def sensed(self, i: int) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                      NDArray[np.float64] | None]:
        """What robot ``i`` senses: as ``world.sensing.sense_one`` on the tick's index."""
        target = None if self._target is None else self._target[i]
        rows = self._nb[self._offsets[i]:self._offsets[i + 1]]
        return rows, self._obs[i][self._obs_valid[i]], target

    def reply(self, i: int, seq: int) -> bytes:
        """The encoded reply of robot ``i`` to a query of ``seq``."""
        tail = self._tails[i]
        if tail is None:
            nb, ob, tg = self.sensed(i)
            tail = self._tails[i] = reply_tail(
                self._t_field, nearest_rows(nb, MAX_SENSED), nearest_rows(ob, MAX_OBSTACLES),
                None if tg is None else (float(tg[0]), float(tg[1])))
        return b"".join((reply_head(i, self._target is not None), msgpack.packb(seq), tail))
