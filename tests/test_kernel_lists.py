"""world.kernel.lists: one CompiledLaw kept over many ticks (its neighbour lists persist) decides
exactly what the numpy law decides on each tick's full SR sets, while robots move a little,
jump, land on one spot, sit on lattices full of ties and at exactly SR, decide in subsets, and
while n changes; and the lists do spare the ring scan."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from agents.controller import Params
from tests.test_kernel_scan import OBSTACLES, laws, numpy_law
from world import kernel
from world.kernel import CompiledLaw
from world.kernel.gather import GATHER
from world.kernel.lists import CAPACITY
from world.kernel.scan import BUFFER, PARALLEL_FROM
from world.physics import advance


def same(kernel: CompiledLaw, pos: np.ndarray, rows: np.ndarray | None, sr: float, law: Params,
         obstacles: np.ndarray, target: np.ndarray | None) -> None:
    """``kernel`` (with whatever lists it holds) against the numpy law, bit for bit."""
    want_rows = np.arange(len(pos)) if rows is None else rows
    want = numpy_law(pos, want_rows, sr, law, obstacles, target)
    if rows is None:  # move() has decide()'s velocity, on the kept lists too, and moves by it
        vel, new, finite = kernel.move(pos, 0.1)  # as physics does
        assert vel.tobytes() == want.velocity.tobytes()  # type: ignore[attr-defined]
        assert new.tobytes() == advance(pos, want.velocity, 0.1).tobytes()  # type: ignore[attr-defined]
        assert finite
    got, s1, s2 = kernel.decide(pos, rows)
    np.testing.assert_array_equal(got.velocity, want.velocity)  # type: ignore[attr-defined]
    np.testing.assert_array_equal(got.goal, want.goal)  # type: ignore[attr-defined]
    np.testing.assert_array_equal(s1, want.i1)  # type: ignore[attr-defined]
    np.testing.assert_array_equal(s2, want.i2)  # type: ignore[attr-defined]


#: One tick's change: small lattice steps (ties survive), small float moves, a jump of a few
#: robots, robots landing on another's spot, n changing (robots added or removed), nothing.
moves = st.sampled_from(["lattice", "float", "jump", "land", "grow", "shrink", "still"])


@given(st.lists(st.tuples(st.integers(-10, 10), st.integers(-10, 10)), min_size=1,
                max_size=40),
       st.lists(st.tuples(moves, st.booleans()), min_size=2, max_size=8),
       st.integers(0, 2**32 - 1), st.sampled_from([1.0, 0.5, 2.0**-140, 1e-150]),
       st.sampled_from([5.0, 2.5, 12.0]), laws, st.booleans(),
       st.sampled_from([None, (0.0, 0.0), (30.0, 5.0)]), st.sampled_from([0.0, 1e5]))
def test_persistent_lists_stay_exact_over_ticks(
        cells: list[tuple[int, int]], ticks: list[tuple[str, bool]], seed: int, scale: float,
        sr: float, law: Params, with_obstacles: bool, target: tuple[float, float] | None,
        offset: float) -> None:
    rng = np.random.default_rng(seed)
    base = offset * scale if scale < 1e-100 else offset  # far offsets would swallow 1e-150 steps
    pos = np.array(cells, dtype=np.float64) * scale + base
    obstacles = (OBSTACLES * np.array([scale, scale, scale]) + np.array([base, base, 0.0])
                 if with_obstacles else np.zeros((0, 3)))
    tgt = None if target is None else np.array(target) * scale + base
    kernel = CompiledLaw(law, sr * scale, obstacles, tgt)
    for move, subset in [("still", False), *ticks]:
        n = len(pos)
        if move == "lattice":  # whole half steps: ties and exact-SR distances survive
            pos = pos + rng.integers(-1, 2, size=pos.shape) * 0.5 * scale
        elif move == "float":
            pos = pos + rng.uniform(-0.3, 0.3, size=pos.shape) * scale
        elif move == "jump":
            k = rng.integers(0, n, size=max(1, n // 5))
            pos = pos.copy()
            pos[k] = pos[k] + rng.integers(-20, 21, size=(len(k), 2)) * scale
        elif move == "land":
            pos = pos.copy()
            pos[rng.integers(0, n, size=max(1, n // 4))] = pos[rng.integers(0, n)]
        elif move == "grow":
            pos = np.concatenate([pos, pos[: rng.integers(1, n + 1)] + 0.5 * scale])
        elif move == "shrink" and n > 1:
            pos = pos[: rng.integers(1, n)]
        rows = None
        if subset:
            rows = np.flatnonzero(rng.random(len(pos)) < 0.5)
            if not rows.size:
                rows = np.array([len(pos) - 1])
        same(kernel, pos, rows, sr * scale, law, obstacles, tgt)


def test_kept_distances_are_lower_bounds_where_float32_is_subnormal() -> None:
    """Lengths of a few 2^-149 (float32's subnormal step): a kept distance rounded up would
    stop robot 0's list scan before robot 3, which moved to be its nearest."""
    u = 2.0**-149
    law = Params(d_u=1.0)
    kernel = CompiledLaw(law, 1.0, np.zeros((0, 3)), None)
    pos = np.array([[0.0, 0.0], [4.5 * u, 0.0], [-4.5 * u, 0.0], [0.0, 4.51 * u]])
    same(kernel, pos, None, 1.0, law, np.zeros((0, 3)), None)
    pos[3, 1] = 4.49 * u  # now nearer to robot 0 than robots 1 and 2
    same(kernel, pos, None, 1.0, law, np.zeros((0, 3)), None)


def test_a_range_whose_square_overflows_still_leaves_out_robots_whose_square_does() -> None:
    """SR = 1e200: SR² is inf, and so is the squared length of a robot 1e155 away, whose
    length (inf, as ``agents.vec.norm`` reads it) is beyond SR on every tick."""
    law = Params(d_u=1.0)
    pos = np.array([[0.0, 0.0], [1e155, 0.0], [2e155, 0.0], [3.0, 4.0]])
    kernel = CompiledLaw(law, 1e200, np.zeros((0, 3)), None)
    with np.errstate(over="ignore"):  # the numpy law's own squares overflow here, to inf
        for _ in range(3):
            same(kernel, pos, None, 1e200, law, np.zeros((0, 3)), None)
            pos = pos + 0.01


@given(st.integers(0, 2**32 - 1), st.sampled_from(["aggregate", "flock"]))
def test_a_moving_swarm_with_a_crowd_on_one_spot(seed: int, mode: str) -> None:
    rng = np.random.default_rng(seed)
    pos = rng.uniform(0.0, 30.0, size=(150, 2))
    pos[: CAPACITY + 5] = pos[0]  # more robots on one spot than a list holds
    law = Params(d_u=2.0, mode=mode)
    target = np.array([15.0, 40.0])
    kernel = CompiledLaw(law, 4.0, OBSTACLES, target)
    for tick in range(6):
        same(kernel, pos, None if tick % 2 else np.arange(0, 150, 3), 4.0, law, OBSTACLES,
             target)
        pos = pos + rng.uniform(-0.1, 0.1, size=pos.shape)


@given(st.integers(0, 2**32 - 1), st.sampled_from(["aggregate", "flock"]))
def test_crowds_beyond_every_buffer(seed: int, mode: str) -> None:
    """A spot holding more robots than a new list's scratch space (``GATHER``: gathered by
    insertion) and than the candidate buffers (``BUFFER``: the ring scan's larger ones); a
    tight cluster larger than the scratch space too, and one smaller but more than a list
    holds (ranks, the farthest left out)."""
    rng = np.random.default_rng(seed)
    n = 640
    pos = rng.uniform(0.0, 50.0, size=(n, 2))
    spot = GATHER + 25
    pos[:spot] = pos[0]
    at = spot
    for size in (GATHER + 40, 2 * CAPACITY):
        pos[at:at + size] = pos[at] + rng.uniform(-0.6, 0.6, size=(size, 2))
        at += size
    law = Params(d_u=2.0, mode=mode)
    target = np.array([15.0, 60.0])
    kernel = CompiledLaw(law, 4.0, OBSTACLES, target)
    assert spot > max(GATHER, BUFFER)
    for tick in range(5):
        same(kernel, pos, None if tick % 2 else np.arange(0, n, 2), 4.0, law, OBSTACLES,
             target)
        pos = pos + rng.uniform(-0.05, 0.05, size=pos.shape)
        pos[: spot // 2] = pos[0]  # half of the spot stays on it


def test_threads_and_lists_on_a_large_swarm() -> None:
    """Above PARALLEL_FROM, on threads: each tick equals a fresh kernel's (a full ring scan,
    itself equal to the numpy law: tests/test_kernel_scan.py) and, after the first, most robots
    are decided on their lists."""
    rng = np.random.default_rng(3)
    n = PARALLEL_FROM + 1500
    pos = rng.uniform(0.0, 160.0, size=(n, 2))
    law = Params(d_u=2.0)
    kernel = CompiledLaw(law, 5.0, OBSTACLES, None)
    alone = CompiledLaw(law, 5.0, OBSTACLES, None)  # move() on the same ticks
    for tick in range(8):
        rows = None if tick != 5 else np.flatnonzero(rng.random(n) < 0.7)
        got, s1, s2 = kernel.decide(pos, rows)
        want, w1, w2 = CompiledLaw(law, 5.0, OBSTACLES, None).decide(pos, rows)
        assert got.velocity.tobytes() == want.velocity.tobytes()
        if rows is None:
            assert alone.move(pos, 0.1)[0].tobytes() == want.velocity.tobytes()
        else:
            alone.decide(pos, rows)
        assert got.goal.tobytes() == want.goal.tobytes()
        np.testing.assert_array_equal(s1, w1)
        np.testing.assert_array_equal(s2, w2)
        if tick == 0:
            assert kernel.rescanned == n
        elif tick in (1, 2):
            assert kernel.rescanned < n // 4
        step = rng.uniform(-0.05, 0.05, size=pos.shape)
        pos = pos + step
    sub = rng.integers(0, n, size=300)
    small = numpy_law(pos, np.sort(np.unique(sub)), 5.0, law, OBSTACLES, None)
    got = kernel.decide(pos, np.sort(np.unique(sub)))[0]
    np.testing.assert_array_equal(got.velocity, small.velocity)  # type: ignore[attr-defined]


@pytest.mark.parametrize("n", [400, PARALLEL_FROM + 200])
def test_fresh_bounds_change_no_result(monkeypatch: pytest.MonkeyPatch, n: int) -> None:
    """lists rule 7: lists put in order of the distances now on every call (refresh 0), never
    (inf) or as shipped give the same bytes tick after tick, each equal to the numpy law (to a
    fresh kernel's ring scan above PARALLEL_FROM, as in the test above: n² is slow in numpy)."""
    rng = np.random.default_rng(11)
    pos = rng.uniform(0.0, 80.0, size=(n, 2))
    law = Params(d_u=2.0)
    kernels = {}
    for refresh in (0.0, kernel.REFRESH, np.inf):
        monkeypatch.setattr(kernel, "REFRESH", refresh)
        kernels[refresh] = CompiledLaw(law, 5.0, OBSTACLES, None)
    for tick in range(10):
        want = (numpy_law(pos, np.arange(n), 5.0, law, OBSTACLES, None).velocity
                if n < PARALLEL_FROM else CompiledLaw(law, 5.0, OBSTACLES, None).move(pos, 0.1)[0])
        for refresh, each in kernels.items():
            monkeypatch.setattr(kernel, "REFRESH", refresh)
            np.testing.assert_array_equal(each.move(pos, 0.1)[0], want)
        moved = kernels[0.0]._moved
        if tick:  # every kept list was put in order now, the others are new: all stamped now
            assert (kernels[0.0]._stamp[:, 1] == moved).all()
            assert (kernels[np.inf]._stamp[:, 1] < moved).any()
        pos = pos + rng.uniform(-0.1, 0.1, size=pos.shape)


def test_a_robot_listed_twice_is_refused() -> None:
    pos = np.random.default_rng(5).uniform(0.0, 20.0, size=(30, 2))
    kernel = CompiledLaw(Params(d_u=2.0), 5.0, OBSTACLES, None)
    with pytest.raises(ValueError, match="distinct"):
        kernel.decide(pos, np.array([3, 7, 3]))
    got = kernel.decide(pos, np.array([3, 7]))[0]  # the kernel is still usable, and exact
    want = numpy_law(pos, np.array([3, 7]), 5.0, Params(d_u=2.0), OBSTACLES, None)
    np.testing.assert_array_equal(got.velocity, want.velocity)  # type: ignore[attr-defined]


@pytest.mark.parametrize("n", [40, PARALLEL_FROM + 7])
def test_move_says_when_a_position_is_not_finite(n: int) -> None:
    """``world.kernel.slots`` rule 4, serial and parallel: finite moves are finite, and a move
    for a dt beyond the floats (0·inf is nan) is reported."""
    law = Params(d_u=1.0, v_max=1.0)
    pos = np.column_stack([np.arange(n) * 0.7, np.zeros(n)])
    vel, new, finite = CompiledLaw(law, 5.0, np.zeros((0, 3)), None).move(pos, 1.0)
    assert finite and np.isfinite(new).all() and np.abs(vel).max() > 0
    _, new, finite = CompiledLaw(law, 5.0, np.zeros((0, 3)), None).move(pos, float("inf"))
    assert not finite and np.isnan(new).any()
