"""A sense reply read and answered in one compiled call: the agent's tick without Python work.

Rules:
1. ``reply_law`` reads only the layout the world writes (``SenseReply.encode``, version 1:
   the map ``type, v, id, seq, t, neighbours, obstacles[, target]`` with float64 numbers and
   bin point arrays) and checks every rule ``SenseReply.decode`` applies to it (sizes, id
   and seq ranges, finite values within the protocol's limits). On such a payload it gives
   status 0, the id, the seq and the law's command (``agents.kernel.one.decide`` on the
   reply's arrays). On anything else (another layout, a refused value) it gives status 1
   and nothing more: the caller decodes the payload with ``protocol.sense_rows``, which
   accepts or refuses it with the protocol's own reason. So status 0 implies that the
   protocol accepts the payload with those values (``tests/test_kernel_reply.py`` checks it
   with hypothesis on valid and corrupted payloads).
2. A bound reader (``bind``) is made once per agent: the kernel's compiled entry point
   (``agents.kernel.jit`` rule 4) with its scratch and ``Law``; ``load`` compiles or loads
   the kernel from numba's cache, which the agent forkserver does once before forking.
3. Pure: no clock, no RNG, no I/O.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from agents.controller import Params
from agents.kernel.jit import entry, jit
from agents.kernel.one import Law, decide, law_of
from protocol import validate as v
from protocol.keys import MAX_ROBOT_ID
from protocol.messages import MAX_OBSTACLES, MAX_SENSED, SenseReply


def _lit(data: bytes) -> NDArray[np.uint8]:
    return np.frombuffer(data, np.uint8).copy()


#: The layout's fixed parts (rule 1): map header aside, keys and the header's values.
HEAD = _lit(b"\xa4type\xabsense_reply\xa1v\x01\xa2id")
SEQ = _lit(b"\xa3seq")
T = _lit(b"\xa1t\xcb")
NEIGHBOURS = _lit(b"\xaaneighbours")
OBSTACLES = _lit(b"\xa9obstacles")
TARGET = _lit(b"\xa6target\x92\xcb")
MAX_BYTES = SenseReply.MAX_BYTES
LIMIT = v.MAX_ABS_COORD
TIME_LIMIT = v.MAX_ABS_TIME
#: What ``reply_law`` gives for a payload it leaves to ``protocol.sense_rows``.
REFUSED = (1, 0, 0, 0.0, 0.0)


def _match(b: bytes, at: int, lit: NDArray[np.uint8]) -> bool:
    if at < 0 or at + lit.shape[0] > len(b):
        return False
    for j in range(lit.shape[0]):  # noqa: SIM110 (numba compiles no generator here)
        if b[at + j] != lit[j]:
            return False
    return True


def _uint(b: bytes, at: int) -> tuple[int, int]:
    """``(value, next)`` of the msgpack unsigned integer at ``at``; next is -1 when there is
    none, or when it is 2**63 or more (the protocol refuses those)."""
    if at < 0 or at >= len(b):
        return 0, -1
    c = b[at]
    if c <= 0x7F:
        return int(c), at + 1
    size = 1 if c == 0xCC else 2 if c == 0xCD else 4 if c == 0xCE else 8 if c == 0xCF else 0
    if size == 0 or at + 1 + size > len(b) or (size == 8 and b[at + 1] >= 0x80):
        return 0, -1
    x = 0
    for j in range(size):
        x = (x << 8) | int(b[at + 1 + j])
    return x, at + 1 + size


def _bin(b: bytes, at: int) -> tuple[int, int, int]:
    """``(start, length, next)`` of the msgpack bin at ``at``; next is -1 when there is none."""
    if at < 0 or at >= len(b):
        return 0, 0, -1
    c = b[at]
    size = 1 if c == 0xC4 else 2 if c == 0xC5 else 4 if c == 0xC6 else 0
    if size == 0 or at + 1 + size > len(b):
        return 0, 0, -1
    length = 0
    for j in range(size):
        length = (length << 8) | int(b[at + 1 + j])
    start = at + 1 + size
    if start + length > len(b):
        return 0, 0, -1
    return start, length, start + length


def _f64(b: bytes, at: int, scratch: NDArray[np.uint64]) -> float:
    """The big-endian float64 at ``at`` (msgpack's float 64)."""
    u = np.uint64(0)
    for j in range(8):
        u = (u << np.uint64(8)) | np.uint64(b[at + j])
    scratch[0] = u
    return float(scratch.view(np.float64)[0])


def _points(b: bytes, start: int, length: int, rows: int) -> tuple[NDArray[np.float64], bool]:
    """A point bin as shape ``(k, 2)`` (float64 little-endian rows), and whether it holds at
    most ``rows`` rows, all finite and within ``LIMIT``."""
    if length % 16 or length // 16 > rows:
        return np.empty((0, 2)), False
    pts = np.frombuffer(b[start:start + length], np.float64).reshape(length // 16, 2)
    for i in range(pts.shape[0]):
        if not (abs(pts[i, 0]) <= LIMIT and abs(pts[i, 1]) <= LIMIT):  # NaN fails too
            return pts, False
    return pts, True


match = jit(_match, inline=True)
uint = jit(_uint, inline=True)
binary = jit(_bin, inline=True)
f64 = jit(_f64, inline=True)
points = jit(_points, inline=True)


def _reply_law(scratch: NDArray[np.uint64], law: Law,
               b: bytes) -> tuple[int, int, int, float, float]:
    """``(status, id, seq, vx, vy)`` of payload ``b`` (rule 1); ``scratch`` has one entry."""
    n = len(b)
    if n > MAX_BYTES or n < 1 or (b[0] != 0x87 and b[0] != 0x88):
        return REFUSED
    rid, at = uint(b, 1 + HEAD.shape[0]) if match(b, 1, HEAD) else (0, -1)
    if at < 0 or rid > MAX_ROBOT_ID or not match(b, at, SEQ):
        return REFUSED
    seq, at = uint(b, at + SEQ.shape[0])
    if not match(b, at, T) or at + T.shape[0] + 8 > n:
        return REFUSED
    t = f64(b, at + T.shape[0], scratch)
    if not abs(t) <= TIME_LIMIT:
        return REFUSED
    at += T.shape[0] + 8
    s0, l0, at = binary(b, at + NEIGHBOURS.shape[0]) if match(b, at, NEIGHBOURS) else (0, 0, -1)
    s1, l1, at = binary(b, at + OBSTACLES.shape[0]) if match(b, at, OBSTACLES) else (0, 0, -1)
    if at < 0:
        return REFUSED
    aim = b[0] == 0x88
    tx = 0.0
    ty = 0.0
    if aim:
        k = at + TARGET.shape[0]
        if not match(b, at, TARGET) or k + 17 > n or b[k + 8] != 0xCB:
            return REFUSED
        tx = f64(b, k, scratch)
        ty = f64(b, k + 9, scratch)
        if not (abs(tx) <= LIMIT and abs(ty) <= LIMIT):
            return REFUSED
        at = k + 17
    if at != n:
        return REFUSED
    pts, ok = points(b, s0, l0, MAX_SENSED)
    obs, ok_obs = points(b, s1, l1, MAX_OBSTACLES)
    if not (ok and ok_obs):
        return REFUSED
    vx, vy = decide(pts, obs, aim, tx, ty, law)
    return 0, rid, seq, vx, vy


reply_law = jit(_reply_law)


#: ``payload -> (status, id, seq, vx, vy)``: ``reply_law`` bound to one robot's law.
ReplyLaw = Callable[[bytes], tuple[int, int, int, float, float]]


def bind(params: Params) -> ReplyLaw | None:
    """The compiled reader for a robot of ``params`` (``reply_law``'s entry point with its
    scratch and ``Law`` bound, rule 2: no Python frame between the agent and the kernel, and
    no dispatcher), or None when the kernel
    does not know one of its fields (``law_of``): the agent then decodes and decides in
    Python."""
    law = law_of(params)
    if law is None:
        return None
    scratch = np.empty(1, np.uint64)
    return functools.partial(entry(reply_law, scratch, law, b""), scratch, law)


def load() -> None:
    """Compiles ``reply_law`` (or loads it from numba's cache) for the agent's argument
    types, so that a process forked after this call starts with it in memory (rule 2)."""
    probe = bind(Params(d_u=1.0))
    assert probe is not None
    probe(b"\x80")
