"""The world's per-tick encoded replies give the bytes of its per-query path (world.replies)."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol import ProtocolError, SenseReply, SenseRequest
from protocol.messages import SenseExchange
from world import replies, sensing
from world.core import WorldCore
from world.replies import exchange_bytes, split_at_seq
from world.scenario import parse

SCEN = """
[scenario]
name = "replies"
mode = "{mode}"
n = {n}
duration = 1.0
dt = 0.1
[swarm]
sr = 5.0
d_u = 2.0
start = "positions"
box_size = [0.0, 0.0]
positions = {positions}
{target}
[runtime]
dead_body = "{dead}"
[sensor]
noise_std = {noise}
"""

# Coordinates on a 0.5 grid put many bodies at exactly SR (5.0) and at equal distances.
coord = st.one_of(st.integers(-16, 16).map(lambda k: 0.5 * k), st.floats(-9.0, 9.0))
point = st.tuples(coord, coord)


def _core(positions: list[tuple[float, float]], target: bool, dead: str,
          noise: float = 0.0) -> WorldCore:
    text = SCEN.format(mode="flock" if target else "aggregate", n=len(positions),
                       positions=[list(p) for p in positions], dead=dead, noise=noise,
                       target="[target]\nposition = [30.0, -4.0]\n[[obstacles]]\ncenter = "
                              "[4.0, 1.0]\nradius = 1.5\n" if target else "")
    return WorldCore(parse(text), "s", 7)


@settings(max_examples=40, deadline=None)
@given(positions=st.lists(point, min_size=1, max_size=12), target=st.booleans(),
       dead=st.sampled_from(["stay", "remove"]), gone=st.sets(st.integers(0, 11)),
       seqs=st.lists(st.integers(0, 2**63 - 1), min_size=1, max_size=3), steps=st.integers(0, 3),
       asked=st.sets(st.integers(0, 11)))
def test_tick_replies_are_the_per_query_bytes(positions: list, target: bool, dead: str,
                                              gone: set, seqs: list, steps: int,
                                              asked: set) -> None:
    core = _core(positions, target, dead)
    n = len(positions)
    for i in sorted(gone):
        if i < n:
            core.set_liveliness(f"tfa/s/alive/{i}", False)
    for k in range(steps):  # a tick in between: the replies follow the new positions
        for i in sorted(asked)[k::2]:  # asked before the tick: their replies are prepared
            if i < n:
                core.answer_sense(f"tfa/s/sense/{i}", SenseRequest(id=i, seq=k, t=0.0).encode())
        for i in range(n):
            core.cmd_vel[i] = (0.5 * (i % 3) - 0.5, 0.25 * k)
            core.cmd_at[i] = 0.0
        core.step(0.1 * k)
    for i in range(n):
        for seq in seqs:
            payload = SenseRequest(id=i, seq=seq, t=1.5).encode()
            answer = core.answer_sense(f"tfa/s/sense/{i}", payload)
            req, slow = core.handle_sense(f"tfa/s/sense/{i}", payload)
            fast = answer.reply
            assert fast == slow.encode() and (answer.robot, answer.request) == (i, payload)
            back = SenseReply.decode(fast)
            assert back.seq == seq and back.id == i
            np.testing.assert_array_equal(back.neighbours, slow.neighbours)
            assert core.exchange(answer) == SenseExchange(request=req, reply=slow).encode()


def test_velocity_requests_and_noisy_sensors_take_the_per_query_path() -> None:
    positions = [(0.0, 0.0), (3.0, 0.0), (0.0, 4.0)]
    noisy, twin = _core(positions, True, "stay", 0.5), _core(positions, True, "stay", 0.5)
    for i in (0, 1, 2, 0):  # same query order, same generator: the same draws, so equal bytes
        payload = SenseRequest(id=i, seq=9, t=0.0).encode()
        assert noisy.answer_sense(f"tfa/s/sense/{i}", payload).reply == \
            twin.handle_sense(f"tfa/s/sense/{i}", payload)[1].encode()
    exact = _core(positions, True, "stay")
    payload = SenseRequest(id=1, seq=3, t=0.0, velocities=True).encode()
    answer = exact.answer_sense("tfa/s/sense/1", payload)
    req, slow = exact.handle_sense("tfa/s/sense/1", payload)
    assert answer.reply == slow.encode() and SenseReply.decode(answer.reply).velocity == (0.0, 0.0)
    assert exact.exchange(answer) == SenseExchange(request=req, reply=slow).encode()


def test_a_request_read_and_one_decoded_get_the_same_answer() -> None:
    """A request in ``encode()``'s layout is read (``protocol.splice``); the same request
    packed another way (fields in another order, a seq not in its shortest form) is decoded:
    the answer is the same, its request the encoded one, and a wrong key is still refused."""
    core = _core([(0.0, 0.0), (3.0, 0.0), (0.0, 4.0)], True, "stay")
    core.step(0.0)
    for seq in (0, 200, 2**40):
        canonical = SenseRequest(id=2, seq=seq, t=0.5).encode()
        other = msgpack.packb({"t": 0.5, "seq": seq, "id": 2, "v": 1, "type": "sense_request"})
        assert other != canonical
        assert core.answer_sense("tfa/s/sense/2", other) == \
            core.answer_sense("tfa/s/sense/2", canonical) == \
            (2, canonical, 1, core.handle_sense("tfa/s/sense/2", canonical)[1].encode())
    for key, reason in (("tfa/s/sense/1", "id-mismatch"), ("tfa/t/sense/2", "bad-key"),
                        ("tfa/s/sense/02", "bad-key")):
        with pytest.raises(ProtocolError, match=reason):
            core.answer_sense(key, SenseRequest(id=2, seq=1, t=0.0).encode())
    with pytest.raises(ProtocolError, match="unknown-robot"):
        core.answer_sense("tfa/s/sense/3", SenseRequest(id=3, seq=1, t=0.0).encode())


@given(robot_id=st.integers(0, 999_999_999), seq=st.integers(0, 2**63 - 1),
       velocities=st.booleans())
def test_splices_are_the_encoders_bytes(robot_id: int, seq: int, velocities: bool) -> None:
    reply = SenseReply(id=robot_id, seq=0, t=2.5, neighbours=np.array([[1.0, -2.0]]),
                       target=(3.0, 4.0))
    head, tail = split_at_seq(reply.encode(), robot_id)
    again = SenseReply(id=robot_id, seq=seq, t=2.5, neighbours=np.array([[1.0, -2.0]]),
                       target=(3.0, 4.0))
    assert head + msgpack.packb(seq) + tail == again.encode()
    req = SenseRequest(id=robot_id, seq=seq, t=1.0, velocities=velocities)
    ex = SenseExchange(request=req, reply=again)
    assert exchange_bytes(req.encode(), again.encode(), ex.version()) == ex.encode()


def test_blocks_of_robots_give_the_same_bytes(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(replies, "BLOCK", 3)  # 11 robots: blocks of 3, the last one short
    positions = [(0.5 * (k % 4) * 3.0, 1.5 * (k // 4)) for k in range(11)]
    core = _core(positions, True, "remove")
    core.set_liveliness("tfa/s/alive/4", False)
    for i in (10, 0, 5, 4, 9, 3):
        payload = SenseRequest(id=i, seq=i, t=0.0).encode()
        assert core.answer_sense(f"tfa/s/sense/{i}", payload).reply == \
            core.handle_sense(f"tfa/s/sense/{i}", payload)[1].encode()


def test_a_tick_prepares_the_replies_of_the_robots_due_to_ask_in_it() -> None:
    core = _core([(0.0, 0.0), (3.0, 0.0), (0.0, 4.0), (2.0, 2.0)], True, "stay")

    def ask(i: int) -> None:
        core.answer_sense(f"tfa/s/sense/{i}", SenseRequest(id=i, seq=1, t=0.0).encode())

    def prepared() -> list[int]:
        tails = [] if core._replies is None else core._replies._tails
        return [i for i, tail in enumerate(tails) if tail is not None]

    core.step(0.0)
    assert prepared() == []  # nobody asked yet: nothing is built ahead
    ask(2)
    ask(0)
    core.step(0.05)
    assert prepared() == [0, 2]
    assert core._replies is not None and core._replies.served == set()  # built, not asked
    ask(3)
    core.step(0.1)
    assert prepared() == [0, 2, 3]  # asked once: the two ticks after it
    ask(0)  # asked again two ticks after its first query: due two ticks from now
    core.step(0.15)
    assert prepared() == [3]
    core.step(0.2)
    assert prepared() == [0]
    core.step(0.25)
    assert prepared() == []  # robots that stopped asking are not built for
    assert core._asked == {}


@settings(max_examples=60)
@given(cells=st.lists(st.tuples(st.integers(-4, 4), st.integers(-4, 4)), min_size=1,
                      max_size=30),
       gone=st.sets(st.integers(0, 29)), sr=st.sampled_from([0.0, 1.0, 2.0, 2.5]))
def test_an_index_without_a_tree_senses_the_same_bodies(cells: list[tuple[int, int]],
                                                       gone: set[int], sr: float) -> None:
    """``world.sensing`` rule 6: proposing every present body gives the tree's bodies, in
    the same order (integer positions: many bodies at exactly SR, several on one spot)."""
    pos = np.array(cells, dtype=np.float64).reshape(-1, 2)
    present = np.array([i not in gone for i in range(len(pos))], dtype=bool)
    indexes = []
    for limit in (-1, 10**9):  # always a tree, never one
        with pytest.MonkeyPatch.context() as patch:
            patch.setattr(sensing, "PROPOSE_ALL", limit)
            indexes.append(sensing.SpatialIndex(pos, present))
    tree, flat = indexes
    assert tree._tree is not None or not present.any()
    assert flat._tree is None
    _, by_tree = tree.within_all(sr)
    _, by_all = flat.within_all(sr)
    for i in range(len(pos)):
        np.testing.assert_array_equal(tree.within(i, sr), flat.within(i, sr))
        np.testing.assert_array_equal(by_tree.rel[i][by_tree.valid[i]],
                                      by_all.rel[i][by_all.valid[i]])


def test_a_reply_built_for_the_next_seq_is_served_for_that_request_only() -> None:
    """``world.core`` rule 3: a due robot's reply to its last seq + 1 is built ahead and
    served for exactly that request (any valid t): the same bytes as the per-query path.
    Another seq, a bad t or another layout goes the other ways, which answer or refuse it."""
    core = _core([(0.0, 0.0), (3.0, 0.0), (0.0, 4.0)], True, "stay")
    core.step(0.0)
    key = "tfa/s/sense/1"
    core.answer_sense(key, SenseRequest(id=1, seq=7, t=0.0).encode())
    core.step(0.05)  # asked once: due in the next two ticks, awaited at seq 8
    awaited = core._awaited[key]
    assert (awaited.robot, awaited.seq) == (1, 8) and list(core._awaited) == [key]
    for t in (0.25, -1e12, 5e-324):
        payload = SenseRequest(id=1, seq=8, t=t).encode()
        answer = core.answer_sense(key, payload)
        assert answer.reply is awaited.reply  # served from the table
        assert answer == (1, payload, 1, core.handle_sense(key, payload)[1].encode())
    assert core._replies is not None and core._replies.served == {1}
    other = SenseRequest(id=1, seq=9, t=0.25).encode()
    assert core.answer_sense(key, other).reply == core.handle_sense(key, other)[1].encode()
    with pytest.raises(ProtocolError, match="not-finite"):
        core.answer_sense(key, SenseRequest(id=1, seq=8, t=float("nan")).encode())
    with pytest.raises(ProtocolError, match="id-mismatch"):  # the head is robot 1's, not 2's
        core.answer_sense("tfa/s/sense/2", SenseRequest(id=1, seq=8, t=0.0).encode())
    core.step(0.1)
    assert core._awaited[key].seq == 10  # the last seq served was 9
    core.set_liveliness("tfa/s/alive/0", False)  # the index changes: nothing is awaited
    assert core._awaited == {}
