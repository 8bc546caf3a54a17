"""The two messages an agent sends every tick, encoded by splicing: the same bytes for less work.

Rules:
1. A ``Spliced`` message is cut once from msgpack's own packing of a message's wire map
   (``Message.to_wire``): the map header, every key and every fixed value are packed when it
   is made, and only the fields that change from tick to tick (seq, t, vel) are packed per
   call, by msgpack, after the conversion the message's ``to_map`` applies (``float``). Its
   bytes are ``encode()``'s, byte for byte: checked when it is made (``ValueError`` if not),
   and with hypothesis in ``tests/test_protocol_splice.py``.
2. Why: an agent wakes on its clock with its caches cold (every line its tick touches comes
   from memory), so what a tick costs follows the code it runs. Measured on this 2-core
   machine, a first call 50 ms after the last: ``SenseRequest(...).encode()`` 156 µs of CPU,
   the splice 62 µs (hot: 3.4 and 0.8 µs).
3. Pure: no clock, no I/O.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import msgpack

from protocol.messages import Command, Message, SenseRequest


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
        self._parts = tuple(parts)
        if self.fill(*(wire[k] for k in varying)) != probe.encode():
            raise ValueError(f"{type(probe).__name__} does not splice into its own encoding")

    def fill(self, *values: Any) -> bytes:
        """The encoded message with ``values`` (wire values: converted as ``to_map`` does)."""
        pack, parts = self._packer.pack, self._parts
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
        self._spliced = Spliced(SenseRequest(id=robot_id, seq=0, t=0.0, velocities=velocities),
                                ("seq", "t"))

    def __call__(self, seq: int, t: float) -> bytes:
        return self._spliced.fill(seq, float(t))


class CommandBytes:
    """``Command(id=robot_id, seq=seq, t=t, vel=vel).encode()`` as ``self(seq, t, vel)``
    (rule 1).

    Args:
        robot_id: The commanding robot.
    """

    def __init__(self, robot_id: int) -> None:
        self._spliced = Spliced(Command(id=robot_id, seq=0, t=0.0, vel=(0.0, 0.0)),
                                ("seq", "t", "vel"))

    def __call__(self, seq: int, t: float, vel: tuple[float, float]) -> bytes:
        return self._spliced.fill(seq, float(t), [float(vel[0]), float(vel[1])])
