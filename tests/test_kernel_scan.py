"""world.kernel.CompiledLaw: the cell-list scan selects exactly what the numpy law selects on
each robot's full SR set (world.sensing.candidates over every robot, in increasing index), and
the velocities are the same floats: lattices full of ties, collinear rows, coincident robots,
robots exactly SR apart (3-4-5 triangles), sides of exactly 2·d_u, empty SR sets, far offsets.
"""

from __future__ import annotations

import numba
import numpy as np
from hypothesis import given
from hypothesis import strategies as st

import world.kernel as kernel
from agents.controller import Params, decide_batch
from world.kernel import CompiledLaw
from world.kernel.scan import PARALLEL_FROM
from world.sensing import candidates, obstacle_points

OBSTACLES = np.array([[0.0, 0.0, 2.0], [6.0, -3.0, 1.0]])


def numpy_law(pos: np.ndarray, rows: np.ndarray, sr: float, law: Params,
              obstacles: np.ndarray, target: np.ndarray | None) -> object:
    """decide_batch on the full SR set of each robot of ``rows`` (the definition)."""
    n = len(pos)
    found = candidates(pos, rows, np.tile(np.arange(n), (len(rows), 1)), sr)
    obs, ook = obstacle_points(pos[rows], obstacles, sr)
    if not len(obstacles):
        obs, ook = np.zeros((len(rows), 0, 2)), np.zeros((len(rows), 0), bool)
    tgt = None if target is None else target[None, :] - pos[rows]
    return decide_batch(found.rel, found.valid, obs, ook, tgt, law)


def check(pos: np.ndarray, sr: float, law: Params, obstacles: np.ndarray,
          target: np.ndarray | None, rows: np.ndarray | None = None) -> None:
    want_rows = np.arange(len(pos)) if rows is None else rows
    want = numpy_law(pos, want_rows, sr, law, obstacles, target)
    # twice: as shipped (most robots decided by their first list), and with first lists of
    # the skin's radius alone (0.2·SR), so that most robots take the ring scan
    for first in (kernel.FIRST, 0.0):
        shipped, kernel.FIRST = kernel.FIRST, first
        try:
            got, s1, s2 = CompiledLaw(law, sr, obstacles, target).decide(pos, rows)
        finally:
            kernel.FIRST = shipped
        np.testing.assert_array_equal(got.velocity, want.velocity)  # type: ignore[attr-defined]
        np.testing.assert_array_equal(got.goal, want.goal)  # type: ignore[attr-defined]
        np.testing.assert_array_equal(s1, want.i1)  # type: ignore[attr-defined]
        np.testing.assert_array_equal(s2, want.i2)  # type: ignore[attr-defined]


laws = st.builds(Params, d_u=st.sampled_from([2.5, 1.0, 4.0]),
                 mode=st.sampled_from(["aggregate", "flock"]),
                 speed_model=st.sampled_from(["constant", "proportional"]),
                 irregular_rule=st.sampled_from(["any_side", "neighbour_side"]))
# Integer and half-integer coordinates: ties, collinear rows, coincident robots, and
# distances of exactly SR = 5 (3-4-5) and exactly 2·d_u = 5.
lattice = st.lists(st.tuples(st.integers(-12, 12), st.integers(-12, 12)), min_size=1,
                   max_size=40)


@given(lattice, st.sampled_from([0.5, 1.0]), st.sampled_from([5.0, 2.5, 12.0, 1e-3]), laws,
       st.booleans(), st.sampled_from([None, (0.0, 0.0), (30.0, 5.0), (2.0, 2.0)]),
       st.sampled_from([0.0, 1e5, -3.3e4]))
def test_lattice_swarms(cells: list[tuple[int, int]], step: float, sr: float, law: Params,
                        with_obstacles: bool, target: tuple[float, float] | None,
                        offset: float) -> None:
    pos = np.array(cells, dtype=np.float64) * step + offset
    obstacles = OBSTACLES + np.array([offset, offset, 0.0]) if with_obstacles else np.zeros((0, 3))
    tgt = None if target is None else np.array(target) + offset
    check(pos, sr, law, obstacles, tgt)


@given(st.integers(1, 60), st.integers(0, 2**32 - 1), st.sampled_from([1.0, 4.0, 30.0]),
       st.sampled_from([3.0, 8.0]), laws, st.booleans())
def test_random_swarms_and_subsets(n: int, seed: int, spread: float, sr: float, law: Params,
                                   subset: bool) -> None:
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-spread, spread, size=(n, 2))
    if n > 3:  # a clump far from the rest, and two robots on one spot
        pos[: n // 3] = pos[: n // 3] * 1e-3 + 50.0
        pos[-1] = pos[-2]
    rows = np.flatnonzero(rng.random(n) < 0.5) if subset else None
    if rows is not None and not rows.size:
        rows = np.array([n - 1])
    check(pos, sr, law, OBSTACLES, np.array([10.0, -4.0]), rows)


def test_empty_sensing_ranges_and_a_single_robot() -> None:
    law = Params(d_u=1.0)
    check(np.array([[0.0, 0.0]]), 5.0, law, np.zeros((0, 3)), None)
    check(np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]]), 5.0, law, np.zeros((0, 3)), None)
    check(np.array([[0.0, 0.0], [5.0, 0.0], [0.0, 5.0]]), 5.0, law, np.zeros((0, 3)), None)


def test_threads_do_not_change_a_result() -> None:
    rng = np.random.default_rng(7)
    pos = rng.uniform(0.0, 120.0, size=(PARALLEL_FROM + 900, 2))
    law = Params(d_u=2.0, mode="flock")
    kernel = CompiledLaw(law, 5.0, OBSTACLES, np.array([60.0, 60.0]))
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = kernel.decide(pos)[0].velocity
        numba.set_num_threads(before)
        many = kernel.decide(pos)[0].velocity
        serial = kernel.decide(pos, np.arange(len(pos)))[0].velocity  # subset path
    finally:
        numba.set_num_threads(before)
    np.testing.assert_array_equal(one, many)
    np.testing.assert_array_equal(one, serial)
    want = numpy_law(pos[:300], np.arange(300), 5.0, law, OBSTACLES, np.array([60.0, 60.0]))
    sub = CompiledLaw(law, 5.0, OBSTACLES, np.array([60.0, 60.0])).decide(pos[:300])[0]
    np.testing.assert_array_equal(sub.velocity, want.velocity)  # type: ignore[attr-defined]
