"""The wire protocol: round trips of every message, every rejection reason, README examples.

``python -m tests.test_protocol`` prints the example blocks of ``protocol/README.md``; the test
``test_readme_examples_are_current`` fails when the README and the code disagree.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from protocol import (
    Command,
    Keys,
    LivelinessEvent,
    ProtocolError,
    SenseExchange,
    SenseReply,
    SenseRequest,
    WorldInfo,
    WorldState,
)
from protocol.messages import MAX_MESSAGE_BYTES, MESSAGE_TYPES, Message, decode_any
from protocol.validate import REASONS
from world.core import WORLD_REASONS
from world.counters import decode_stats, encode_stats

README = Path(__file__).resolve().parent.parent / "protocol" / "README.md"

_SCENARIO = ('[scenario]\nname = "tiny"\nmode = "aggregate"\nn = 2\nduration = 1.0\n'
             'dt = 0.05\n\n[swarm]\nsr = 20.0\nd_u = 4.0\nbox_size = [4.0, 4.0]\n')
_REQ = SenseRequest(id=3, seq=42, t=12.5)
_REPLY = SenseReply(id=3, seq=42, t=8.25, neighbours=np.array([[4.0, 0.0], [-1.5, 2.0]]),
                    obstacles=np.array([[0.0, -6.0]]), target=(96.0, -3.0))

#: One example of every message (and of the world's stats map), as in protocol/README.md.
EXAMPLES: dict[str, Message] = {
    "sense_request": _REQ,
    "sense_reply": _REPLY,
    "command": Command(id=3, seq=42, t=12.51, vel=(1.5, -0.25)),
    "world_state": WorldState(t=8.25, tick=165, ids=np.array([0, 1]),
                              pos=np.array([[1.0, 2.0], [5.0, 2.0]]),
                              vel=np.array([[0.5, 0.0], [0.0, 0.0]]),
                              alive=np.array([True, False])),
    "world_info": WorldInfo(swarm="default", scenario=_SCENARIO, sr=20.0, tick=0.05,
                            speed_limit=1.0, ids=(0, 1), obstacles=np.array([[40.0, 6.0, 3.0]]),
                            target=None),
    "sense_exchange": SenseExchange(request=_REQ, reply=_REPLY),
    "liveliness": LivelinessEvent(key="tfa/default/alive/3", kind="delete", t=30.0),
    # Version 2: a law that uses velocities asks for them, and the reply carries them.
    "sense_request_v2": SenseRequest(id=3, seq=42, t=12.5, velocities=True),
    "sense_reply_v2": dataclasses.replace(
        _REPLY, velocity=(0.5, 0.0), neighbour_velocities=np.array([[-0.5, 0.25], [0.0, -1.0]])),
}
STATS_EXAMPLE = {"rejected": {"cmd/bad-version": 1, "sense/id-mismatch": 2},
                 "traffic": {"commands": 480, "served": 482, "states": 100},
                 "rejected_total": 3, "t": 10.0, "tick": 200, "n": 2, "waiting": 0,
                 "alive": 1, "gone": 1, "late_ticks": 0, "served_matched": 0}


def _set(value: Any) -> bool:
    return value is not None and value is not False


def human(msg: Any) -> Any:
    """A message as plain JSON-able values: arrays as nested lists, tuples as lists."""
    if isinstance(msg, Message):  # version-2 fields only where they are set
        return {f.name: human(getattr(msg, f.name)) for f in dataclasses.fields(msg)
                if f.name not in msg.V2_FIELDS or _set(getattr(msg, f.name))}
    if isinstance(msg, np.ndarray):
        return msg.tolist()
    if isinstance(msg, tuple | list):
        return [human(x) for x in msg]
    return msg


def example_blocks() -> str:
    """The README's example section body, generated from ``EXAMPLES``."""
    out = []
    for name, msg in EXAMPLES.items():
        out += [f"<!-- example {name} -->", f"`{type(msg).__name__}`:", "```json",
                json.dumps(human(msg)), "```", "```hex", msg.encode().hex(), "```", ""]
    out += ["<!-- example world_stats -->", "world stats map:", "```json",
            json.dumps(STATS_EXAMPLE), "```", "```hex",
            encode_stats(STATS_EXAMPLE, {}).hex(), "```"]
    return "\n".join(out)


def readme_examples() -> dict[str, tuple[Any, bytes]]:
    """``name -> (documented values, hex bytes)`` parsed from the README."""
    text = README.read_text(encoding="utf-8")
    found = re.findall(r"<!-- example (\w+) -->\n[^\n]*\n```json\n(.*?)\n```\n```hex\n"
                       r"([0-9a-f]+)\n```", text)
    return {name: (json.loads(doc), bytes.fromhex(hx)) for name, doc, hx in found}


# ------------------------------------------------------------------------------- README
def test_readme_hex_decodes_to_the_documented_message() -> None:
    examples = readme_examples()
    assert set(examples) == {*EXAMPLES, "world_stats"}
    for name, (documented, payload) in examples.items():
        if name == "world_stats":
            data = decode_stats(payload)
            assert {k: v for k, v in data.items() if k not in ("type", "v")} == documented
            continue
        msg = decode_any(payload)
        assert name.removesuffix("_v2") == msg.TYPE
        assert msg.version() == (2 if name.endswith("_v2") else 1)
        assert human(msg) == documented, name
        assert msg.encode() == payload, f"{name}: encoding is not canonical"


def test_readme_examples_are_current() -> None:
    assert example_blocks() in README.read_text(encoding="utf-8"), \
        "protocol/README.md examples are stale: run python -m tests.test_protocol"


def test_readme_lists_every_key_and_reason() -> None:
    text = README.read_text(encoding="utf-8")
    k = Keys("S")
    for key in (k.sense(7), k.cmd(7), k.alive(7), k.world_alive, k.state, k.info, k.served(7),
                k.stats):
        assert key.replace("tfa/S/", "tfa/<swarm>/").replace("/7", "/<id>") in text, key
    for reason in (*REASONS, *WORLD_REASONS):
        assert f"`{reason}`" in text, reason
    for name in MESSAGE_TYPES:
        assert f'"{name}"' in text, name


# ---------------------------------------------------------------------------- round trip
@pytest.mark.parametrize("name", list(EXAMPLES))
def test_round_trip(name: str) -> None:
    msg = EXAMPLES[name]
    back = type(msg).decode(msg.encode())
    assert human(back) == human(msg)
    assert human(decode_any(msg.encode())) == human(msg)


points = st.lists(st.tuples(st.floats(-1e6, 1e6), st.floats(-1e6, 1e6)), max_size=40)


@given(nb=points, ob=points, seq=st.integers(0, 2**63 - 1), rid=st.integers(0, 999_999_999),
       t=st.floats(-1e12, 1e12), target=st.none() | st.tuples(st.floats(-1e6, 1e6),
                                                              st.floats(-1e6, 1e6)))
def test_sense_reply_round_trip_property(nb: list, ob: list, seq: int, rid: int, t: float,
                                         target: tuple[float, float] | None) -> None:
    reply = SenseReply(id=rid, seq=seq, t=t, neighbours=np.array(nb).reshape(-1, 2),
                       obstacles=np.array(ob).reshape(-1, 2), target=target)
    back = SenseReply.decode(reply.encode())
    assert human(back) == human(reply)
    assert back.neighbours.dtype == np.float64 and back.neighbours.shape == (len(nb), 2)


@given(vx=st.floats(-1e3, 1e3), vy=st.floats(-1e3, 1e3), seq=st.integers(0, 2**63 - 1))
def test_command_round_trip_property(vx: float, vy: float, seq: int) -> None:
    cmd = Command(id=0, seq=seq, t=0.0, vel=(vx, vy))
    assert Command.decode(cmd.encode()) == cmd


@given(st.binary(max_size=200))
def test_decoders_raise_only_protocol_errors_on_bytes(payload: bytes) -> None:
    for kind in MESSAGE_TYPES.values():
        try:
            kind.decode(payload)
        except ProtocolError as exc:
            assert exc.reason in REASONS


json_like = st.recursive(
    st.none() | st.booleans() | st.integers(-2**63, 2**64 - 1) | st.floats()
    | st.text(max_size=8) | st.binary(max_size=40),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner,
                                                                max_size=6),
    max_leaves=12)


@given(fields=st.dictionaries(st.sampled_from(["id", "seq", "t", "vel", "neighbours",
                                               "obstacles", "target", "ids", "pos", "alive",
                                               "tick", "swarm", "scenario", "sr",
                                               "speed_limit", "request", "reply", "key",
                                               "kind"]), json_like, max_size=8),
       kind=st.sampled_from(sorted(MESSAGE_TYPES)))
def test_decoders_raise_only_protocol_errors_on_maps(fields: dict, kind: str) -> None:
    payload = msgpack.packb({"type": kind, "v": 1, **fields}, use_bin_type=True)
    try:
        MESSAGE_TYPES[kind].decode(payload)
    except ProtocolError as exc:
        assert exc.reason in REASONS


# ------------------------------------------------------------------------------ rejects
def _map(cls: type[Message], /, **changes: Any) -> bytes:
    base = msgpack.unpackb(EXAMPLES[cls.TYPE].encode(), raw=False)
    base.update(changes)
    return msgpack.packb({k: v for k, v in base.items() if v is not _DROP}, use_bin_type=True)


_DROP = object()
_NAN = math.nan

#: (case, message class, payload, expected reason): one row per way of being wrong.
REJECTS = [
    ("garbage", Command, b"\xc1\x00\xff", "not-msgpack"),
    ("empty", SenseRequest, b"", "not-msgpack"),
    ("truncated", SenseReply, EXAMPLES["sense_reply"].encode()[:-5], "not-msgpack"),
    ("two objects", Command, EXAMPLES["command"].encode() * 2, "not-msgpack"),
    ("oversize", Command, b"\x00" * (MAX_MESSAGE_BYTES + 1), "too-large"),
    ("array top", Command, msgpack.packb([1, 2]), "not-a-map"),
    ("wrong type", Command, _map(Command, type="sense_request"), "bad-type"),
    ("no type", Command, _map(Command, type=_DROP), "bad-type"),
    ("version 3", Command, _map(Command, v=3), "bad-version"),
    ("version true", Command, _map(Command, v=True), "bad-version"),
    ("version 1.0", SenseRequest, _map(SenseRequest, v=1.0), "bad-version"),
    ("version 2.0", SenseRequest, _map(SenseRequest, v=2.0), "bad-version"),
    ("no version", SenseRequest, _map(SenseRequest, v=_DROP), "bad-version"),
    ("missing vel", Command, _map(Command, vel=_DROP), "missing-field"),
    ("extra field", SenseRequest, _map(SenseRequest, hello=1), "unknown-field"),
    ("vel of 3", Command, _map(Command, vel=[1.0, 2.0, 3.0]), "bad-field"),
    ("string seq", Command, _map(Command, seq="1"), "bad-field"),
    ("bool id", Command, _map(Command, id=True), "bad-field"),
    ("float seq", Command, _map(Command, seq=42.0), "bad-field"),
    ("points as list", SenseReply, _map(SenseReply, neighbours=[[1.0, 2.0]]), "bad-field"),
    ("odd bin", SenseReply, _map(SenseReply, neighbours=b"\0" * 12), "bad-field"),
    ("ids length", WorldState, _map(WorldState, ids=b"\0\0\0\0"), "bad-field"),
    ("nan vel", Command, _map(Command, vel=[_NAN, 0.0]), "not-finite"),
    ("inf t", SenseRequest, _map(SenseRequest, t=math.inf), "not-finite"),
    ("nan point", SenseReply, _map(SenseReply, obstacles=np.array([[_NAN, 0.0]]).tobytes()),
     "not-finite"),
    ("fast", Command, _map(Command, vel=[2e3, 0.0]), "out-of-range"),
    ("negative id", SenseRequest, _map(SenseRequest, id=-1), "out-of-range"),
    ("huge id", SenseRequest, _map(SenseRequest, id=10**9), "out-of-range"),
    ("far point", SenseReply, _map(SenseReply, neighbours=np.array([[2e6, 0.0]]).tobytes()),
     "out-of-range"),
    ("too many", SenseReply, _map(SenseReply, neighbours=b"\0" * (16 * 4097)), "too-many"),
    ("duplicate ids", WorldState, _map(WorldState, ids=np.array([1, 1], "<u4").tobytes()),
     "bad-id"),
    ("swarm with slash", WorldInfo, _map(WorldInfo, swarm="a/b"), "bad-swarm"),
    ("exchange mismatch", SenseExchange,
     _map(SenseExchange, reply={**msgpack.unpackb(EXAMPLES["sense_reply"].encode()), "seq": 7}),
     "id-mismatch"),
    ("bad kind", LivelinessEvent, _map(LivelinessEvent, kind="gone"), "bad-field"),
]


@pytest.mark.parametrize(("case", "kind", "payload", "reason"), REJECTS,
                         ids=[r[0] for r in REJECTS])
def test_rejection_reason(case: str, kind: type[Message], payload: bytes, reason: str) -> None:
    with pytest.raises(ProtocolError) as err:
        kind.decode(payload)
    assert err.value.reason == reason, err.value


def test_key_rejections() -> None:
    k = Keys("s")
    for key in ("tfa/s/sense/007", "tfa/s/sense/x", "tfa/t/sense/1", "tfa/s/sense/1/2",
                "tfa/s/sense/-1", "tfa/s/sense/"):
        with pytest.raises(ProtocolError) as err:
            k.robot_id_of(key, "sense")
        assert err.value.reason == "bad-key", key
    assert k.robot_id_of("tfa/s/world/served/12", "served") == 12
    with pytest.raises(ProtocolError, match="bad-swarm"):
        Keys("a b")
    with pytest.raises(ProtocolError, match="bad-id"):
        k.cmd(-1)


def test_every_decoder_reason_has_a_row() -> None:
    covered = {r[3] for r in REJECTS} | {"bad-key"}  # bad-key: test_key_rejections
    assert covered == set(REASONS)


if __name__ == "__main__":
    print(example_blocks())
