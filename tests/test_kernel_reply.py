"""agents.kernel.reply: a reply it reads is one the protocol accepts, with the same id, seq and
law; what it does not read (other layouts, refused values) it leaves to protocol.sense_rows."""

from __future__ import annotations

import functools
import math

import msgpack
import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from agents.controller import Observation, Params, decide
from agents.kernel.reply import bind, reply_law
from protocol import SenseReply
from protocol.errors import ProtocolError
from protocol.keys import MAX_ROBOT_ID
from tests.test_fast_law import params

LAW = Params(d_u=2.0, mode="flock", radius=0.25, safety="barrier", arrival="settle")
coord = st.one_of(st.floats(-30.0, 30.0), st.sampled_from([0.0, -0.0, 1e-160, 1e6, -1e6]))
rows = st.lists(st.tuples(coord, coord), max_size=6)
replies = st.builds(
    SenseReply, id=st.one_of(st.integers(0, 300), st.sampled_from([MAX_ROBOT_ID, 2**16])),
    seq=st.one_of(st.integers(0, 2**20), st.sampled_from([0, 127, 128, 2**32, 2**63 - 1])),
    t=st.one_of(st.floats(-1e12, 1e12), st.sampled_from([0.0, 1e12])),
    neighbours=rows.map(lambda r: np.array(r, dtype=np.float64).reshape(-1, 2)),
    obstacles=rows.map(lambda r: np.array(r[:3], dtype=np.float64).reshape(-1, 2)),
    target=st.one_of(st.none(), st.tuples(coord, coord)))


def _law(reply: SenseReply, p: Params) -> np.ndarray:
    return np.asarray(decide(Observation(
        neighbours=reply.neighbours, obstacles=reply.obstacles,
        target=None if reply.target is None else np.array(reply.target)), p))


@settings(max_examples=300)
@given(reply=replies, p=params)
@example(reply=SenseReply(id=0, seq=0, t=0.0), p=LAW)
def test_the_worlds_layout_is_read_and_decided(reply: SenseReply, p: Params) -> None:
    read = bind(p)
    assert read is not None
    status, rid, seq, vx, vy = read(reply.encode())
    assert (status, rid, seq) == (0, reply.id, reply.seq)
    np.testing.assert_allclose((vx, vy), _law(reply, p), rtol=0, atol=1e-12)


def _accepted(payload: bytes) -> SenseReply | None:
    try:
        return SenseReply.decode(payload)
    except ProtocolError:
        return None


@settings(max_examples=400)
@given(reply=replies, at=st.integers(0, 10_000), byte=st.integers(0, 255),
       how=st.sampled_from(["set", "cut", "insert", "drop"]))
def test_what_it_reads_the_protocol_accepts_with_the_same_values(
        reply: SenseReply, at: int, byte: int, how: str) -> None:
    good = reply.encode()
    i = at % len(good)
    payload = {"set": good[:i] + bytes([byte]) + good[i + 1:], "cut": good[:i],
               "insert": good[:i] + bytes([byte]) + good[i:],
               "drop": good[:i] + good[i + 1:]}[how]
    read = bind(LAW)
    assert read is not None
    status, rid, seq, vx, vy = read(payload)
    if status != 0:
        return  # left to protocol.sense_rows, which accepts or refuses it with its reason
    got = _accepted(payload)
    assert got is not None, "read a payload the protocol refuses"
    assert (rid, seq) == (got.id, got.seq)
    np.testing.assert_allclose((vx, vy), _law(got, LAW), rtol=0, atol=1e-12)


def test_refused_values_and_other_layouts_are_left_to_python() -> None:
    read = bind(LAW)
    assert read is not None
    base = SenseReply(id=3, seq=9, t=1.5, neighbours=np.array([[1.0, 2.0], [3.0, -1.0]]),
                      target=(10.0, 0.0))
    assert read(base.encode())[0] == 0
    fields = msgpack.unpackb(base.encode())
    for change, reason in [({"neighbours": np.array([math.nan, 0.0]).tobytes()}, "not-finite"),
                           ({"neighbours": np.array([2e6, 0.0]).tobytes()}, "out-of-range"),
                           ({"seq": 2**63}, "out-of-range"), ({"t": 2e12}, "out-of-range"),
                           ({"target": [math.inf, 0.0]}, "not-finite"),
                           ({"id": MAX_ROBOT_ID + 1}, "out-of-range"),
                           ({"neighbours": bytes(24)}, "bad-field"),
                           ({"obstacles": bytes(16 * 1025)}, "too-many"),
                           ({"extra": 1}, "unknown-field")]:
        payload = msgpack.packb({**fields, **change})
        assert read(payload)[0] == 1
        try:
            SenseReply.decode(payload)
        except ProtocolError as exc:
            assert exc.reason == reason
        else:
            raise AssertionError(f"the protocol accepted {change}")
    # Valid, but not the world's layout: keys in another order, an integer t, a v2 reply.
    for payload in (msgpack.packb(dict(reversed(list(fields.items())))),
                    msgpack.packb({**fields, "t": 2}),
                    SenseReply(id=3, seq=9, t=1.5, neighbours=base.neighbours,
                               velocity=(0.0, 0.0),
                               neighbour_velocities=np.zeros((2, 2))).encode()):
        assert read(payload)[0] == 1
        assert _accepted(payload) is not None


def test_the_world_service_writes_the_layout_it_reads() -> None:
    from protocol.messages import SenseRequest
    from world.core import WorldCore
    from world.scenario import load

    scenario = load("flock20")
    core = WorldCore(scenario, "default", 1)
    for i in range(scenario.n):
        core.set_liveliness(f"tfa/default/alive/{i}", True)
    law = scenario.robot_config().controller(0.1).params
    read = bind(law)
    assert read is not None
    for i in range(scenario.n):
        reply = core.answer_sense(f"tfa/default/sense/{i}",
                                  SenseRequest(id=i, seq=5 + i, t=0.0).encode()).reply
        status, rid, seq, vx, vy = read(reply)
        assert (status, rid, seq) == (0, i, 5 + i)
        np.testing.assert_allclose((vx, vy), _law(SenseReply.decode(reply), law), rtol=0,
                                   atol=1e-12)


def test_the_bound_reader_is_the_kernels_entry_point_and_reads_as_the_dispatcher() -> None:
    """``agents.kernel.jit`` rule 4: the agent calls the compiled entry point, not numba's
    dispatcher; both give the same values, and the entry point takes only its types."""
    law = Params(d_u=1.0, mode="flock")
    read = bind(law)
    assert isinstance(read, functools.partial)
    assert read.func is not reply_law and read.func.__name__ == reply_law.py_func.__name__
    payload = SenseReply(id=4, seq=9, t=0.5, neighbours=np.array([[1.0, 0.5], [-0.5, 2.0]]),
                         target=(3.0, -1.0)).encode()
    got = read(payload)
    assert got[0] == 0 and got == reply_law(*read.args, payload)
    with pytest.raises(TypeError):
        read("not bytes")  # type: ignore[arg-type]
