"""The protocol checks type and value exactly: ``True`` is not ``1``, ``1.0`` is not ``1``.

For every field of every message (the header's ``type`` and ``v`` included, and the fields of
the messages nested in ``SenseExchange``), hypothesis puts a boolean, a float, an int subclass
or a big int in its place, and the decoder must do what ``protocol/README.md`` says: an int
field takes only an integer in range, a float field takes a float or an integer (never a
boolean) within its range and hands back a ``float``, anything else is rejected with a reason.
Each value is tried twice: in a map built in Python (``check_header`` + ``from_map``, where int
subclasses and integers beyond 64 bits exist) and on the wire (msgpack, where they do not).
"""

from __future__ import annotations

import copy
import enum
import math
from typing import Any

import msgpack
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from protocol import ProtocolError
from protocol.keys import MAX_ROBOT_ID
from protocol.messages import MESSAGE_TYPES, VERSIONS, Message
from protocol.validate import MAX_ABS_COORD, MAX_ABS_SPEED
from tests.test_protocol import EXAMPLES
from world.counters import decode_stats, encode_stats


class Int(int):
    """An int subclass: equal to an int, but not one."""


class Float(float):
    """A float subclass: equal to a float, but not one."""


Small = enum.IntEnum("Small", {"ONE": 1, "THREE": 3, "FORTY_TWO": 42})

#: Kind of each number field: (lo, hi) of an int field, or the limit of a float field.
#: A message's version is one of the integers protocol/README.md lists (1, and 2 for v2 fields).
INT_KINDS = {"id": (0, MAX_ROBOT_ID), "seq": (0, 2**63 - 1),
             "version": (min(VERSIONS), max(VERSIONS))}
FLOAT_KINDS = {"time": 1e12, "coord": MAX_ABS_COORD, "speed": MAX_ABS_SPEED}

#: Every field of every message, as a path into its map, and its kind. Kinds that are not
#: numbers (tag, str, swarm, bin, list, map) must refuse every number.
_HEADER = [(("type",), "tag"), (("v",), "version")]
_REQUEST = [(("id",), "id"), (("seq",), "seq"), (("t",), "time")]
_REPLY = [*_REQUEST, (("neighbours",), "bin"), (("obstacles",), "bin"), (("target",), "list"),
          (("target", 0), "coord"), (("target", 1), "coord")]
FIELDS: dict[str, list[tuple[tuple[Any, ...], str]]] = {
    "sense_request": [*_HEADER, *_REQUEST],
    "sense_reply": [*_HEADER, *_REPLY],
    "command": [*_HEADER, *_REQUEST, (("vel",), "list"), (("vel", 0), "speed"),
                (("vel", 1), "speed")],
    "world_state": [*_HEADER, (("t",), "time"), (("tick",), "seq"), (("ids",), "bin"),
                    (("pos",), "bin"), (("vel",), "bin"), (("alive",), "bin")],
    "world_info": [*_HEADER, (("swarm",), "swarm"), (("scenario",), "str"), (("sr",), "coord"),
                   (("tick",), "coord"), (("speed_limit",), "speed"), (("ids",), "list"),
                   (("ids", 0), "id"), (("ids", 1), "id"), (("obstacles",), "bin"),
                   (("target",), "list"), (("target", 0), "coord"), (("target", 1), "coord")],
    "sense_exchange": [*_HEADER, (("request",), "map"), (("reply",), "map"),
                       *[(("request", *p), k) for p, k in _HEADER + _REQUEST],
                       *[(("reply", *p), k) for p, k in _HEADER + _REPLY]],
    "liveliness": [*_HEADER, (("key",), "str"), (("kind",), "str"), (("t",), "time")],
}
#: SenseExchange pairs request and reply by id and seq: those two are changed in both at once.
PAIRED = {("request", f): ("reply", f) for f in ("id", "seq")}
PAIRED.update({b: a for a, b in PAIRED.items()})

#: The reasons a decoder may give for a number in a field of each kind.
REASONS = {"id": {"bad-field", "out-of-range"}, "seq": {"bad-field", "out-of-range"},
           "version": {"bad-version"}, "tag": {"bad-type"}, "swarm": {"bad-swarm"},
           **{k: {"bad-field", "not-finite", "out-of-range"} for k in FLOAT_KINDS},
           **{k: {"bad-field"} for k in ("str", "bin", "list", "map")}}


def base_map(kind: str) -> dict[str, Any]:
    """The README example of ``kind`` as a plain map (a ``WorldInfo`` with a target)."""
    data = msgpack.unpackb(EXAMPLES[kind].encode(), raw=False)
    if kind == "world_info":
        data["target"] = [96.0, -3.0]
    return data


def replaced(data: dict[str, Any], path: tuple[Any, ...], value: Any) -> dict[str, Any]:
    out = copy.deepcopy(data)
    for p in (path, PAIRED.get(path)):
        if p is not None:
            node = out
            for step in p[:-1]:
                node = node[step]
            node[p[-1]] = value
    return out


def accepts(kind: str, value: Any) -> bool:
    """What protocol/README.md says a receiver does with ``value`` in a field of ``kind``."""
    if kind in INT_KINDS:
        lo, hi = INT_KINDS[kind]
        return type(value) is int and lo <= value <= hi
    if kind in FLOAT_KINDS:
        if type(value) is int:
            return abs(value) <= FLOAT_KINDS[kind]
        return type(value) is float and math.isfinite(value) and abs(value) <= FLOAT_KINDS[kind]
    return False  # no number is a string, a bin, a list or a map


def decoded_at(msg: Any, path: tuple[Any, ...]) -> Any:
    node = msg
    for step in path:
        node = node[step] if isinstance(step, int) else getattr(node, step)
    return node


def check(kind_of_msg: str, path: tuple[Any, ...], kind: str, value: Any,
          decode: Any) -> None:
    """Decodes a map holding ``value`` at ``path`` and checks the outcome against the spec."""
    data = replaced(base_map(kind_of_msg), path, value)
    want = accepts(kind, value)
    try:
        msg = decode(data)
    except ProtocolError as exc:
        assert not want, f"{kind_of_msg} {path}={value!r} ({type(value).__name__}) refused: {exc}"
        assert exc.reason in REASONS[kind], f"{path}={value!r}: {exc}"
        return
    assert want, f"{kind_of_msg} {path}={value!r} ({type(value).__name__}) was accepted"
    if kind in ("version", "tag"):
        return
    got = decoded_at(msg, path)
    if kind in INT_KINDS:
        assert type(got) is int and got == value
    else:
        assert type(got) is float and got == float(value)


def from_python(kind_of_msg: str) -> Any:
    cls: type[Message] = MESSAGE_TYPES[kind_of_msg]
    return lambda data: cls.from_map(cls.check_header(data))


def from_wire(kind_of_msg: str) -> Any:
    return lambda payload: MESSAGE_TYPES[kind_of_msg].decode(payload)


BIG = [2**31, 2**32, 2**53 + 1, 2**63 - 1, 2**63, 2**64 - 1, 2**64, -2**63, -2**63 - 1,
       10**12, 10**12 + 1, 10**400, -10**400, 10**5000]
numbers = st.one_of(
    st.booleans(),
    st.sampled_from([0, 1, 2, 3, 42, -1, 0.0, 1.0, -0.0, 3.0, 42.0, 1e12, 1e6, 1e3, 1e3 + 1e-9,
                     math.nan, math.inf, -math.inf]),
    st.floats(),
    st.integers(-2**70, 2**70).map(float),
    st.integers(-2**70, 2**70),
    st.integers(-5, 2**40),
    st.sampled_from(BIG),
    st.sampled_from([*BIG, 0, 1, 3, 42, 10**9]).map(Int),
    st.sampled_from(list(Small)),
    st.floats().map(Float),
    st.sampled_from([np.int64(1), np.float64(1.0), np.int32(3), np.bool_(True)]),
)
CASES = [(m, p, k) for m, fields in FIELDS.items() for p, k in fields]


@pytest.mark.parametrize(("kind_of_msg", "path", "kind"), CASES,
                         ids=[f"{m}.{'.'.join(map(str, p))}" for m, p, _ in CASES])
@given(value=numbers)
def test_every_field_checks_type_and_value_exactly(kind_of_msg: str, path: tuple[Any, ...],
                                                   kind: str, value: Any) -> None:
    check(kind_of_msg, path, kind, value, from_python(kind_of_msg))
    try:  # on the wire: what msgpack can carry, as the receiver gets it back
        payload = msgpack.packb(replaced(base_map(kind_of_msg), path, value), use_bin_type=True)
    except (OverflowError, TypeError):
        return  # beyond 64 bits, or a numpy scalar: it cannot be sent
    wire_value = decoded_at(_Map(msgpack.unpackb(payload, raw=False)), path)
    wire = from_wire(kind_of_msg)
    check(kind_of_msg, path, kind, wire_value,
          lambda data: wire(msgpack.packb(data, use_bin_type=True)))


class _Map:
    """Attribute access into a plain map, so ``decoded_at`` walks a map like a message."""

    def __init__(self, data: dict[str, Any]) -> None:
        self._data = data

    def __getattr__(self, name: str) -> Any:
        value = self._data[name]
        return _Map(value) if isinstance(value, dict) else value


def test_the_readme_examples_still_decode() -> None:
    for kind in FIELDS:
        from_python(kind)(base_map(kind))


@given(value=numbers)
def test_the_world_stats_map_takes_only_the_integer_version(value: Any) -> None:
    try:
        payload = msgpack.packb({"type": "world_stats", "v": value}, use_bin_type=True)
    except (OverflowError, TypeError):
        return
    sent = msgpack.unpackb(payload, raw=False)["v"]
    if type(sent) is int and sent == 1:
        assert decode_stats(payload)["v"] == 1
        return
    try:
        decode_stats(payload)
    except ProtocolError as exc:
        assert exc.reason == "bad-version"
    else:
        raise AssertionError(f"v={sent!r} accepted")
    assert decode_stats(encode_stats({}, {}))["v"] == 1
