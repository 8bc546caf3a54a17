"""Seeded hostile payloads for the world's and the agents' inputs (pure: no I/O, no clock).

Rules:
1. ``generate(seed, count, message, key_ids)`` yields ``Hostile`` items: the robot id of the key
   the payload goes to, the bytes, and the kind of damage. The same seed gives the same items.
2. Every item is invalid for a receiver of ``message`` on that key: the decoder rejects it, or
   its id is not the key's (``wrong-id``). ``expected_reason`` says why, with the protocol's own
   decoders, so a test can compare a receiver's counts with what was sent.
3. Kinds: random bytes, truncated msgpack, wrong types, NaN and inf, huge arrays, unknown
   versions, oversized messages (rare: > ``MAX_MESSAGE_BYTES``), unknown and missing fields,
   out-of-range numbers, a wrong type tag, not a map, and ids that are not the key's.
4. ``generate_queries`` yields queries for the world's ``world/info`` and ``world/stats``
   queryables (which take nothing): each carries a payload, an attachment or selector
   parameters, on the plain keys or on odd selectors (wildcards) that also reach them.
5. ``generate_tokens`` yields distinct liveliness key tails under ``alive/`` that name no robot
   of an ``n``-robot world (not an id, negative, leading zero, huge, beyond ``n``, nested,
   wildcards); ``token_reason`` says how the world rejects each one.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import msgpack
import numpy as np

from protocol.errors import ProtocolError
from protocol.keys import MAX_ROBOT_ID, Keys
from protocol.messages import (
    MAX_MESSAGE_BYTES,
    MAX_SENSED,
    Command,
    SenseReply,
    SenseRequest,
    WorldInfo,
)

#: The message a receiver expects on each input, by name.
MESSAGES: dict[str, type] = {"command": Command, "sense_request": SenseRequest,
                             "sense_reply": SenseReply, "world_info": WorldInfo}
#: Values wrong for every field of every message that is not a string (no field is null, a
#: map, bytes or a string other than the type tag), and for string fields.
WRONG_VALUES: tuple[Any, ...] = (None, "x", {"k": 1}, b"\x00", "")
WRONG_FOR_STRINGS: tuple[Any, ...] = (None, {"k": 1}, b"\x00", 1.5, ["x"])
NOT_FINITE = (math.nan, math.inf, -math.inf)
#: One oversized payload per this many items (each is ~1 MiB on the wire).
OVERSIZED_EVERY = 5000


@dataclass(frozen=True)
class Hostile:
    """One hostile payload.

    Attributes:
        key_id: The robot id of the key it is sent on (``.../cmd/<id>``, ``.../sense/<id>``).
        payload: The bytes.
        kind: What is wrong with it (one of ``KINDS`` or ``oversized``).
    """

    key_id: int
    payload: bytes
    kind: str


def _pack(obj: Any) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)


def valid_map(message: str, rid: int, seq: int) -> dict[str, Any]:
    """A valid wire map of ``message`` for robot ``rid`` (the base that kinds damage)."""
    if message == "command":
        msg: Any = Command(id=rid, seq=seq, t=1.0, vel=(0.5, -0.25))
    elif message == "sense_request":
        msg = SenseRequest(id=rid, seq=seq, t=1.0)
    elif message == "sense_reply":
        msg = SenseReply(id=rid, seq=seq, t=1.0, neighbours=np.array([[1.0, 2.0]]),
                         obstacles=np.zeros((0, 2)), target=(3.0, 4.0))
    else:  # a world_info for a world of robot ``rid`` alone
        msg = WorldInfo(swarm="default", scenario=f"# run {seq}\n", sr=20.0, tick=0.05,
                        speed_limit=1.0, ids=(rid,), target=(3.0, 4.0))
    return {"type": message, "v": 1, **msg.to_map()}


def _fields(base: dict[str, Any]) -> list[str]:
    """The required fields of the base's message (an optional one may be null or absent)."""
    return list(MESSAGES[base["type"]].REQUIRED)


def _random_bytes(rng: np.random.Generator, base: dict[str, Any], rid: int) -> bytes:
    return rng.bytes(int(rng.integers(0, 96)))


def _truncated(rng: np.random.Generator, base: dict[str, Any], rid: int) -> bytes:
    whole = _pack(base)
    return whole[: int(rng.integers(0, len(whole)))]


def _wrong_type(rng: np.random.Generator, base: dict[str, Any], rid: int) -> bytes:
    field = _fields(base)[int(rng.integers(len(_fields(base))))]
    wrong = WRONG_FOR_STRINGS if isinstance(base[field], str) else WRONG_VALUES
    return _pack({**base, field: wrong[int(rng.integers(len(wrong)))]})


def _not_finite(rng: np.random.Generator, base: dict[str, Any], rid: int) -> bytes:
    bad = NOT_FINITE[int(rng.integers(3))]
    if "vel" in base and rng.random() < 0.5:
        vel = list(base["vel"])
        vel[int(rng.integers(2))] = bad
        return _pack({**base, "vel": vel})
    if "neighbours" in base and rng.random() < 0.5:
        return _pack({**base, "neighbours": np.array([[bad, 1.0]], "<f8").tobytes()})
    return _pack({**base, "t": bad})


def _huge_array(rng: np.random.Generator, base: dict[str, Any], rid: int) -> bytes:
    size = int(rng.integers(3, 2_000))
    if "neighbours" in base and rng.random() < 0.5:  # more rows than a reply may carry
        rows = MAX_SENSED + int(rng.integers(1, 100))
        return _pack({**base, "neighbours": np.zeros((rows, 2), "<f8").tobytes()})
    field = "vel" if "vel" in base else ("target" if "target" in base else "t")
    return _pack({**base, field: [0.0] * size})


def _unknown_version(rng: np.random.Generator, base: dict[str, Any], rid: int) -> bytes:
    version = int(rng.choice([0, 3, 7, 255, -1, 2**40]))  # the protocol speaks 1 and 2
    return _pack({**base, "v": version})


def _unknown_field(rng: np.random.Generator, base: dict[str, Any], rid: int) -> bytes:
    return _pack({**base, f"extra{int(rng.integers(100))}": 1})


def _missing_field(rng: np.random.Generator, base: dict[str, Any], rid: int) -> bytes:
    drop = _fields(base)[int(rng.integers(len(_fields(base))))]
    return _pack({k: val for k, val in base.items() if k != drop})


def _out_of_range(rng: np.random.Generator, base: dict[str, Any], rid: int) -> bytes:
    choice = int(rng.integers(3))
    if choice == 0:
        return _pack({**base, "seq": -int(rng.integers(1, 1000))})
    if choice == 1 and "vel" in base:
        return _pack({**base, "vel": [float(rng.uniform(1e4, 1e300)), 0.0]})
    return _pack({**base, "t": float(rng.uniform(1e13, 1e300))})


def _wrong_tag(rng: np.random.Generator, base: dict[str, Any], rid: int) -> bytes:
    tags = [m for m in ("command", "sense_request", "sense_reply", "world_state", "nope")
            if m != base["type"]]
    return _pack({**base, "type": tags[int(rng.integers(len(tags)))]})


def _not_a_map(rng: np.random.Generator, base: dict[str, Any], rid: int) -> bytes:
    values = [list(base.values()), int(rng.integers(-2**31, 2**31)), "command", 1.5, None]
    return _pack(values[int(rng.integers(len(values)))])


def _wrong_id(rng: np.random.Generator, base: dict[str, Any], rid: int) -> bytes:
    other = int(rng.integers(0, 1000))
    other = other if other != rid else other + 1
    return _pack({**base, "id": other})


KINDS: dict[str, Callable[[np.random.Generator, dict[str, Any], int], bytes]] = {
    "random-bytes": _random_bytes, "truncated": _truncated, "wrong-type": _wrong_type,
    "not-finite": _not_finite, "huge-array": _huge_array, "unknown-version": _unknown_version,
    "unknown-field": _unknown_field, "missing-field": _missing_field,
    "out-of-range": _out_of_range, "wrong-tag": _wrong_tag, "not-a-map": _not_a_map,
    "wrong-id": _wrong_id,
}


def oversized(rng: np.random.Generator, base: dict[str, Any]) -> bytes:
    """A well-formed map padded past ``MAX_MESSAGE_BYTES``."""
    pad = int(rng.integers(1, 4096))
    return _pack({**base, "pad": b"\x00" * (MAX_MESSAGE_BYTES + pad)})


def generate(seed: int, count: int, message: str, key_ids: Sequence[int]) -> Iterator[Hostile]:
    """Yields ``count`` hostile payloads for receivers of ``message``.

    Args:
        seed: Seed of the generator (``numpy.random.default_rng``).
        count: How many to yield.
        message: ``command``, ``sense_request``, ``sense_reply`` or ``world_info``.
        key_ids: Robot ids of the keys to spread them over (picked uniformly).
    """
    if message not in MESSAGES:
        raise ValueError(f"message must be one of {sorted(MESSAGES)}, got {message!r}")
    rng = np.random.default_rng(seed)
    names = list(KINDS)
    ids = list(key_ids)
    for k in range(count):
        rid = ids[int(rng.integers(len(ids)))]
        base = valid_map(message, rid, k + 1)
        if k % OVERSIZED_EVERY == OVERSIZED_EVERY - 1:
            yield Hostile(rid, oversized(rng, base), "oversized")
            continue
        kind = names[int(rng.integers(len(names)))]
        yield Hostile(rid, KINDS[kind](rng, base, rid), kind)


def expected_reason(message: str, item: Hostile) -> str | None:
    """Why a receiver of ``message`` on ``item.key_id``'s key rejects ``item``, or None.

    The reason is the decoder's ``ProtocolError.reason``, or ``id-mismatch`` for a valid
    message whose id is not the key's. None means the payload would be accepted (a bug in the
    generator: the tests assert it never happens).
    """
    try:
        decoded = MESSAGES[message].decode(item.payload)
    except ProtocolError as exc:
        return exc.reason
    return "id-mismatch" if getattr(decoded, "id", item.key_id) != item.key_id else None


# ------------------------------------------------------------------------------ info and stats
#: Selectors (under ``tfa/<swarm>/``) that reach the info or the stats queryable, or both.
QUERY_KEYS = ("world/info", "world/stats", "world/*", "world/**", "**", "*/info", "*/stats",
              "world/info/**", "*/*")
#: Selector parameters (after the ``?``), odd and long ones included. Zenoh drops empty ones
#: on the way (``;;;`` and ``=`` arrive as no parameters at all), so none of these is empty.
PARAMETERS = ("a=b", "_time=[now(-1s)..]", ";;;a", "=x", "k=v;k=w", "%00=\xff", "\u00e9=\u00fc",
              "id=3;seq=-1", "x" * 4096)
QUERY_KINDS = ("payload", "attachment", "parameters", "everything")


@dataclass(frozen=True)
class HostileQuery:
    """One hostile query for the world's info and stats queryables.

    Attributes:
        selector: Key expression and parameters under ``tfa/<swarm>/`` (``world/info?a=b``).
        payload: The query's payload, or None.
        attachment: The query's attachment, or None.
        kind: What it carries (one of ``QUERY_KINDS``); never nothing.
    """

    selector: str
    payload: bytes | None
    attachment: bytes | None
    kind: str

    @property
    def key(self) -> str:
        """The key expression part of ``selector`` (under ``tfa/<swarm>/``)."""
        return self.selector.split("?", 1)[0]


def _query_payload(rng: np.random.Generator, k: int) -> bytes:
    choice = int(rng.integers(4))
    if k % OVERSIZED_EVERY == OVERSIZED_EVERY - 1:
        return b"\x00" * (MAX_MESSAGE_BYTES + 1)
    if choice == 0:
        return b""
    if choice == 1:
        return _pack(valid_map("sense_request", int(rng.integers(0, 10)), k + 1))
    return rng.bytes(int(rng.integers(1, 96)))


def generate_queries(seed: int, count: int) -> Iterator[HostileQuery]:
    """Yields ``count`` hostile info/stats queries (seeded like ``generate``)."""
    rng = np.random.default_rng(seed)
    for k in range(count):
        key = QUERY_KEYS[int(rng.integers(len(QUERY_KEYS)))]
        kind = QUERY_KINDS[int(rng.integers(len(QUERY_KINDS)))]
        every = kind == "everything"
        payload = _query_payload(rng, k) if every or kind == "payload" else None
        attachment = (rng.bytes(int(rng.integers(0, 64))) if every or kind == "attachment"
                      else None)
        params = (PARAMETERS[int(rng.integers(len(PARAMETERS)))]
                  if every or kind == "parameters" else "")
        yield HostileQuery(f"{key}?{params}" if params else key, payload, attachment, kind)


# ------------------------------------------------------------------------------ liveliness
_LETTERS = "abcxyzXYZ_-.~+"


def _token_tail(rng: np.random.Generator, n: int) -> str:
    choice = int(rng.integers(10))
    if choice == 0:   # not an integer
        return "".join(_LETTERS[int(i)] for i in rng.integers(len(_LETTERS),
                                                               size=int(rng.integers(1, 12))))
    if choice == 1:   # negative
        return f"-{int(rng.integers(1, 10**6))}"
    if choice == 2:   # a leading zero
        return f"0{int(rng.integers(0, 10**6))}"
    if choice == 3:   # past MAX_ROBOT_ID (up to 30 digits)
        return str(MAX_ROBOT_ID + 1 + int(rng.integers(0, 10**9)) * 10**int(rng.integers(0, 21)))
    if choice in (4, 5):  # well-formed, not in this world
        return str(int(rng.integers(n, MAX_ROBOT_ID + 1)))
    if choice == 6:   # nested under a valid id
        return f"{int(rng.integers(0, n))}/{int(rng.integers(0, 10**6))}"
    if choice == 7:   # number-like but not decimal
        forms = ("{}.0", "{}e0", "+{}", "0x{:x}", " {}", "{} ", "\u0661{}")
        return forms[int(rng.integers(len(forms)))].format(int(rng.integers(0, n)))
    if choice == 8:   # sub-chunk wildcards
        return f"{int(rng.integers(0, 10**6))}$*"
    return ("*", "**")[int(rng.integers(2))]  # chunk wildcards


def generate_tokens(seed: int, count: int, n: int) -> list[str]:
    """``count`` distinct key tails for liveliness tokens ``tfa/<swarm>/alive/<tail>``.

    None names a robot of an ``n``-robot world (``token_reason`` is never None for them).
    """
    rng = np.random.default_rng(seed)
    tails: dict[str, None] = {}
    while len(tails) < count:
        tails.setdefault(_token_tail(rng, n), None)
    return list(tails)


def token_reason(keys: Keys, tail: str, n: int) -> str | None:
    """Why a world of ``n`` robots rejects the token ``alive/<tail>`` (None: a robot's own)."""
    try:
        robot = keys.robot_id_of(f"{keys.prefix}/alive/{tail}", "alive")
    except ProtocolError as exc:
        return exc.reason
    return "unknown-robot" if robot >= n else None
