"""agents.kernel.one: the compiled one-robot law equals the numpy law (the definition) and
agents.fast, on the inputs of tests/test_fast_law.py."""

from __future__ import annotations

import dataclasses

import numpy as np
from hypothesis import example, given, settings
from hypothesis import strategies as st

from agents import fast
from agents.controller import Observation, Params, decide
from agents.kernel.one import decide_points, law_of
from tests.test_fast_law import near, params, point, points


def _three(nb: list, ob: list, target: tuple | None, p: Params) -> tuple:
    obs = Observation(neighbours=np.array(nb, dtype=np.float64).reshape(-1, 2),
                      obstacles=np.array(ob, dtype=np.float64).reshape(-1, 2),
                      target=None if target is None else np.array(target, dtype=np.float64))
    law = law_of(p)
    assert law is not None
    compiled = decide_points(np.array(nb, dtype=np.float64).reshape(-1, 2),
                             np.array(ob, dtype=np.float64).reshape(-1, 2), target, law)
    return decide(obs, p), fast.decide(nb, ob, target, p), compiled


@settings(max_examples=300)
@given(nb=points, ob=st.lists(st.one_of(point, near), max_size=3),
       target=st.one_of(st.none(), point), p=params)
@example(nb=[], ob=[], target=None, p=Params(d_u=2.0))
@example(nb=[(4.0, 0.0)], ob=[], target=(10.0, 0.0), p=Params(d_u=2.0, mode="flock"))
@example(nb=[(2.0, 0.0), (-2.0, 0.0)], ob=[], target=None, p=Params(d_u=2.0))  # collinear
@example(nb=[(2.0, 0.0), (0.0, 2.0), (-2.0, 0.0)], ob=[(0.0, 0.0)], target=(0.0, 0.0),
         p=Params(d_u=1.0, mode="flock", safety="barrier", radius=0.5, arrival="settle"))
@example(nb=[(1.0, 0.0), (1.0, 0.0), (0.0, 1.0)], ob=[], target=None, p=Params(d_u=2.0))  # tie
def test_compiled_law_is_the_numpy_law_and_the_fast_one(nb: list, ob: list,
                                                        target: tuple | None,
                                                        p: Params) -> None:
    slow, quick, compiled = _three(nb, ob, target, p)
    np.testing.assert_allclose(compiled, slow, rtol=0, atol=1e-12)
    np.testing.assert_allclose(compiled, quick, rtol=0, atol=1e-12)
    assert all(type(x) is float for x in compiled)


@settings(max_examples=150)
@given(nb=st.lists(st.tuples(st.floats(-1.2, 1.2), st.floats(-1.2, 1.2)), min_size=2,
                   max_size=6),
       ob=st.lists(st.tuples(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0)), max_size=2),
       target=st.one_of(st.none(), point), p=params)
def test_compiled_law_with_bodies_in_contact(nb: list, ob: list, target: tuple | None,
                                             p: Params) -> None:
    # Crowded bodies: several barrier constraints at once, infeasible sets included.
    slow, quick, compiled = _three(nb, ob, target, p)
    np.testing.assert_allclose(compiled, slow, rtol=0, atol=1e-12)
    np.testing.assert_allclose(compiled, quick, rtol=0, atol=1e-12)


def test_a_params_field_it_does_not_know_leaves_the_law_to_python() -> None:
    @dataclasses.dataclass(frozen=True)
    class Later(Params):
        new_option: float = 0.0

    assert law_of(Params(d_u=2.0)) is not None
    assert law_of(Later(d_u=2.0)) is None
