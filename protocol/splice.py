"""The two messages an agent sends every tick, encoded by splicing: the same bytes for less work.

Rules:
1. A ``Spliced`` message is cut once from msgpack's own packing of a message's wire map
   (``Message.to_wire``): the map header, every key and every fixed value are packed when it
   is made, and only the fields that change from tick to tick (seq, t, vel) are packed per
   call, by msgpack, after the conversion the message's ``to_map`` applies (``float``). Its
   bytes are ``encode()``'s, byte for byte: checked when it is made (``ValueError`` if not),
   and with hypothesis in ``tests/test_protocol_splice.py``. ``RequestBytes`` and
   ``CommandBytes`` write their floats themselves, as msgpack writes a Python ``float``
   (float 64: tag 0xcb and the big-endian double, ``struct``), in one join.
2. Why: an agent wakes on its clock with its caches cold (every line its tick touches comes
   from memory), so what a tick costs follows the code it runs. Measured on this 2-core
   machine, a first call 50 ms after the last: ``SenseRequest(...).encode()`` 156 µs of CPU,
   the splice 62 µs (hot: 3.4 and 0.8 µs); a command by ``Spliced.fill`` 132 µs, by
   ``CommandBytes`` 68 (a request: 103 and 67).
3. Read back. ``read_request`` and ``read_command`` take a payload in exactly the bytes
   ``encode()`` gives for a version-1 request or a command (the parts cut here from its own
   packing, each number in msgpack's shortest form, floats as float 64) whose values the
   protocol accepts, and give its values; anything else gives None, and the caller decodes
   it (``Message.decode``), which accepts or refuses it with the protocol's reason. So a
   value read implies that ``decode`` accepts the payload with it, and that the payload is
   its ``encode()`` (``tests/test_protocol_splice.py``, with hypothesis on valid and
   corrupted payloads). Why: the world wakes for each query with its caches cold; a read
   costs a third of a decode there (rule 2's measure: 61 against 159 µs of CPU).
4. Awaited requests. ``request_head(id, seq)`` is what ``SenseRequest(id, seq, t).encode()``
   (version 1) holds before t's 8 bytes, whatever t is; ``awaits(payload, head)`` says whether
   a payload is that head and a t the protocol accepts, so that a reply built ahead for a
   robot's next seq can be served on one comparison (``world.core`` rule 3).
5. Pure: no clock, no I/O.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from typing import Any

import msgpack

from protocol.keys import MAX_ROBOT_ID
from protocol.messages import Command, Message, SenseRequest
from protocol.validate import MAX_ABS_SPEED, MAX_ABS_TIME, MAX_INT

#: A float 64 with its msgpack tag (0xcb), and a list of two (0x92, then two of them).
_F64 = struct.Struct(">Bd")
_VEC2 = struct.Struct(">BBdBd")
_TAG_F64, _TAG_VEC2 = 0xCB, 0x92


class Spliced:
    """A message's encoded bytes with slots for the values of ``varying``.

    Args:
        probe: The message with any values in the varying fields.
        varying: Names of fields of its wire map, in the map's order.

    Raises:
        ValueError: when a name is not in the wire map, or the cut bytes are not
            ``probe.encode()``'s (rule 1).
    """

    def __init__(self, probe: Message, varying: Sequence[str]) -> None:
        wire = probe.to_wire()
        names = [k for k in wire if k in varying]
        if names != list(varying):
            raise ValueError(f"{varying} are not fields of {type(probe).__name__}, in order")
        self._packer = msgpack.Packer(use_bin_type=True)
        pack = self._packer.pack
        parts, chunk = [], self._packer.pack_map_header(len(wire))
        for key, value in wire.items():
            chunk += pack(key)
            if key in varying:
                parts.append(chunk)
                chunk = b""
            else:
                chunk += pack(value)
        parts.append(chunk)
        self.parts = tuple(parts)  # the fixed bytes around the varying values (rule 3)
        if self.fill(*(wire[k] for k in varying)) != probe.encode():
            raise ValueError(f"{type(probe).__name__} does not splice into its own encoding")

    def fill(self, *values: Any) -> bytes:
        """The encoded message with ``values`` (wire values: converted as ``to_map`` does)."""
        pack, parts = self._packer.pack, self.parts
        out = [parts[0]]
        for value, part in zip(values, parts[1:], strict=True):
            out += (pack(value), part)
        return b"".join(out)


class RequestBytes:
    """``SenseRequest(id=robot_id, seq=seq, t=t, velocities=velocities).encode()`` as
    ``self(seq, t)`` (rule 1).

    Args:
        robot_id: The asking robot.
        velocities: Version 2: ask for the measured velocities.
    """

    def __init__(self, robot_id: int, velocities: bool = False) -> None:
        spliced = Spliced(SenseRequest(id=robot_id, seq=0, t=0.0, velocities=velocities),
                          ("seq", "t"))
        self._head, self._t, self._end = spliced.parts
        self._pack = msgpack.Packer(use_bin_type=True).pack

    def __call__(self, seq: int, t: float) -> bytes:
        return b"".join((self._head, self._pack(seq), self._t, _F64.pack(_TAG_F64, float(t)),
                         self._end))


class CommandBytes:
    """``Command(id=robot_id, seq=seq, t=t, vel=vel).encode()`` as ``self(seq, t, vel)``
    (rule 1).

    Args:
        robot_id: The commanding robot.
    """

    def __init__(self, robot_id: int) -> None:
        spliced = Spliced(Command(id=robot_id, seq=0, t=0.0, vel=(0.0, 0.0)),
                          ("seq", "t", "vel"))
        self._head, self._t, self._vel, self._end = spliced.parts
        self._pack = msgpack.Packer(use_bin_type=True).pack

    def __call__(self, seq: int, t: float, vel: tuple[float, float]) -> bytes:
        return b"".join((self._head, self._pack(seq), self._t, _F64.pack(_TAG_F64, float(t)),
                         self._vel, _VEC2.pack(_TAG_VEC2, _TAG_F64, float(vel[0]), _TAG_F64,
                                               float(vel[1])), self._end))


#: msgpack's uint tags: the width of each and the least value it holds in msgpack's own
#: (shortest) packing.
_UINT = {0xCC: (1, 0x80), 0xCD: (2, 0x100), 0xCE: (4, 0x10000), 0xCF: (8, 0x100000000)}
_REQUEST = Spliced(SenseRequest(id=0, seq=0, t=0.0), ("id", "seq", "t")).parts
_COMMAND = Spliced(Command(id=0, seq=0, t=0.0, vel=(0.0, 0.0)), ("id", "seq", "t", "vel")).parts


def _uint(b: bytes, at: int) -> tuple[int, int]:
    """``(value, next)`` of the unsigned integer at ``at`` in msgpack's shortest packing;
    next is -1 when there is none there."""
    if at >= len(b):
        return 0, -1
    tag = b[at]
    if tag < 0x80:
        return tag, at + 1
    width = _UINT.get(tag)
    if width is None or at + 1 + width[0] > len(b):
        return 0, -1
    end = at + 1 + width[0]
    value = int.from_bytes(b[at + 1:end], "big")
    return (value, end) if value >= width[1] else (0, -1)


def _id_seq(b: bytes, parts: tuple[bytes, ...]) -> tuple[int, int, int]:
    """``(id, seq, next)`` of a payload that starts with ``parts[0]``, id, ``parts[1]``, seq
    and ``parts[2]``, both in the protocol's ranges; next (-1 when not) is after ``parts[2]``."""
    if not b.startswith(parts[0]):
        return 0, 0, -1
    rid, at = _uint(b, len(parts[0]))
    if at < 0 or rid > MAX_ROBOT_ID or not b.startswith(parts[1], at):
        return 0, 0, -1
    seq, at = _uint(b, at + len(parts[1]))
    if at < 0 or seq > MAX_INT or not b.startswith(parts[2], at):
        return 0, 0, -1
    return rid, seq, at + len(parts[2])


def read_request(b: bytes) -> tuple[int, int, float] | None:
    """``(id, seq, t)`` of a version-1 ``SenseRequest`` in its ``encode()`` bytes (rule 3).

    Returns:
        The values, or None: the payload may still be a valid request (decode it).
    """
    rid, seq, at = _id_seq(b, _REQUEST)
    if at < 0 or len(b) != at + _F64.size:
        return None
    tag, t = _F64.unpack_from(b, at)
    return (rid, seq, t) if tag == _TAG_F64 and abs(t) <= MAX_ABS_TIME else None


def request_head(robot_id: int, seq: int) -> bytes:
    """The bytes of ``SenseRequest(id=robot_id, seq=seq, t=t).encode()`` before t's value
    (rule 4), for ids and seqs in the protocol's ranges."""
    pack = msgpack.packb
    return b"".join((_REQUEST[0], pack(robot_id), _REQUEST[1], pack(seq), _REQUEST[2],
                     bytes((_TAG_F64,))))


def awaits(b: bytes, head: bytes) -> bool:
    """Whether ``b`` is ``head`` (``request_head``) and a t the protocol accepts (rule 4)."""
    return (len(b) == len(head) + 8 and b.startswith(head)
            and abs(_F64.unpack_from(b, len(head) - 1)[1]) <= MAX_ABS_TIME)


def read_command(b: bytes) -> tuple[int, int, float, float, float] | None:
    """``(id, seq, t, vx, vy)`` of a ``Command`` in its ``encode()`` bytes (rule 3).

    Returns:
        The values (velocity in units/s), or None: the payload may still be a valid
        command (decode it).
    """
    rid, seq, at = _id_seq(b, _COMMAND)
    vel = at + _F64.size + len(_COMMAND[3])
    if at < 0 or len(b) != vel + _VEC2.size or not b.startswith(_COMMAND[3], at + _F64.size):
        return None
    tag, t = _F64.unpack_from(b, at)
    head, tag_x, vx, tag_y, vy = _VEC2.unpack_from(b, vel)
    if not (tag == tag_x == tag_y == _TAG_F64 and head == _TAG_VEC2 and abs(t) <= MAX_ABS_TIME
            and abs(vx) <= MAX_ABS_SPEED and abs(vy) <= MAX_ABS_SPEED):
        return None
    return rid, seq, t, vx, vy
