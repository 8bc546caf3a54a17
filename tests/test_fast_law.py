"""agents.fast and agents.kernel.one: the one-robot TFA law in Python floats and in numba loops
equals the numpy law (the definition)."""

from __future__ import annotations

import dataclasses

import msgpack
import numpy as np
from hypothesis import example, given, settings
from hypothesis import strategies as st

from agents import fast
from agents.controller import Observation, Params, decide
from agents.kernel.one import decide_points, law_of

# Half-unit grid points give ties, collinear triples, the robot on a segment's line and sides of
# exactly 2·d_u (d_u in {1, 2, 2.5}); the floats give generic cases and near-zero lengths.
grid = st.integers(-12, 12).map(lambda k: 0.5 * k)
tiny = st.sampled_from([0.0, 1e-160, -1e-160, 1e-9])
coord = st.one_of(grid, st.floats(-20.0, 20.0), tiny)
point = st.tuples(coord, coord)
near = st.tuples(st.one_of(tiny, st.floats(-2.0, 2.0)), st.one_of(tiny, st.floats(-2.0, 2.0)))
points = st.lists(st.one_of(point, near), max_size=7)
params = st.builds(
    Params, d_u=st.sampled_from([1.0, 2.0, 2.5, 3.7]),
    mode=st.sampled_from(["aggregate", "flock"]),
    speed_model=st.sampled_from(["constant", "proportional"]),
    v_max=st.sampled_from([0.5, 1.0, 2.0]), gain=st.sampled_from([0.5, 1.0, 3.0]),
    period=st.sampled_from([0.05, 0.1, 0.37]), margin=st.sampled_from([1.0, 3.0]),
    virtual_distance=st.sampled_from([None, 2.0, 4.0]),
    irregular_rule=st.sampled_from(["any_side", "neighbour_side"]),
    radius=st.sampled_from([0.0, 0.25, 0.5]), safety=st.sampled_from(["off", "barrier"]),
    safety_gain=st.sampled_from([2.0, 5.0, 10.0]), safety_margin=st.sampled_from([0.0, 0.1]),
    arrival=st.sampled_from(["paper", "settle"]), rest_tolerance=st.sampled_from([0.0, 0.04]))


def _check(nb: list, ob: list, target: tuple | None, p: Params) -> None:
    """``agents.fast.decide`` and ``agents.kernel.one.decide`` against the numpy law."""
    pts = np.array(nb, dtype=np.float64).reshape(-1, 2)
    obs = np.array(ob, dtype=np.float64).reshape(-1, 2)
    slow = decide(Observation(neighbours=pts, obstacles=obs, target=None if target is None
                              else np.array(target, dtype=np.float64)), p)
    law = law_of(p)
    assert law is not None
    for quick in (fast.decide(nb, ob, target, p), decide_points(pts, obs, target, law)):
        assert all(type(x) is float for x in quick)
        np.testing.assert_allclose(quick, slow, rtol=0, atol=1e-12)


@settings(max_examples=300)
@given(nb=points, ob=st.lists(st.one_of(point, near), max_size=3),
       target=st.one_of(st.none(), point), p=params)
@example(nb=[], ob=[], target=None, p=Params(d_u=2.0))
@example(nb=[(4.0, 0.0)], ob=[], target=(10.0, 0.0), p=Params(d_u=2.0, mode="flock"))
@example(nb=[(2.0, 0.0), (-2.0, 0.0)], ob=[], target=None, p=Params(d_u=2.0))  # collinear
@example(nb=[(2.0, 0.0), (0.0, 2.0), (-2.0, 0.0)], ob=[(0.0, 0.0)], target=(0.0, 0.0),
         p=Params(d_u=1.0, mode="flock", safety="barrier", radius=0.5, arrival="settle"))
@example(nb=[(1.0, 0.0), (1.0, 0.0), (0.0, 1.0)], ob=[], target=None, p=Params(d_u=2.0))  # tie
def test_one_robot_laws_are_the_numpy_law(nb: list, ob: list, target: tuple | None,
                                          p: Params) -> None:
    _check(nb, ob, target, p)


@settings(max_examples=150)
@given(nb=st.lists(st.tuples(st.floats(-1.2, 1.2), st.floats(-1.2, 1.2)), min_size=2,
                   max_size=6),
       ob=st.lists(st.tuples(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0)), max_size=2),
       target=st.one_of(st.none(), point), p=params)
def test_one_robot_laws_with_bodies_in_contact(nb: list, ob: list, target: tuple | None,
                                               p: Params) -> None:
    # Crowded bodies: several barrier constraints active at once, infeasible sets included.
    _check(nb, ob, target, p)


def test_a_params_field_the_kernel_does_not_know_leaves_the_law_to_python() -> None:
    @dataclasses.dataclass(frozen=True)
    class Later(Params):
        new_option: float = 0.0

    assert law_of(Params(d_u=2.0)) is not None
    assert law_of(Later(d_u=2.0)) is None


def test_agent_runs_tfa_compiled_or_fast_and_other_laws_by_numpy() -> None:
    from agents.laws import Controller
    from agents.process import Decided, law_of_reply, observation_of
    from protocol import SenseReply
    from protocol.sense_rows import SenseRows

    reply = SenseReply(id=1, seq=2, t=0.5, neighbours=np.array([[3.0, 1.0], [-1.0, 2.5]]),
                       obstacles=np.array([[0.5, -0.5]]), target=(20.0, 3.0))
    p = Params(d_u=2.0, mode="flock", radius=0.25, safety="barrier", arrival="settle")
    tfa = Controller(law="tfa", params=p)
    want = tfa.decide(observation_of(reply))
    decode, decide = law_of_reply(tfa)
    # The world's layout: read and decided in one compiled call (agents.kernel.reply).
    sensed = decode(reply.encode())
    assert isinstance(sensed, Decided) and (sensed.id, sensed.seq) == (1, 2)
    got = decide(sensed)
    assert isinstance(got[0], float) and isinstance(got[1], float)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    # Another valid layout (keys reordered): decoded to lists, agents.fast decides.
    fields = msgpack.unpackb(reply.encode())
    other = msgpack.packb(dict(reversed(list(fields.items()))))
    sensed = decode(other)
    assert isinstance(sensed, SenseRows)
    np.testing.assert_allclose(decide(sensed), want, rtol=0, atol=1e-12)
    assert tfa.spec.one_robot is not None and tfa.spec.one_reply is not None
    for name in ("reynolds", "olfati_saber"):  # no fast path: the agent runs the numpy law
        law = Controller(law=name, params=p)
        assert law.spec.one_robot is None
        decode, decide = law_of_reply(law)
        assert decode == SenseReply.decode
        assert all(type(x) is float for x in decide(decode(reply.encode())))  # a Command's
