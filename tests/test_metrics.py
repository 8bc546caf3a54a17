"""Unit and property tests of world.metrics on hand-built configurations with derived answers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from agents.neighbours import select_pair
from world import metrics as m

H = math.sqrt(3.0) / 2.0


def lattice(rows: int, cols: int, d_u: float) -> np.ndarray:
    """A triangular lattice patch of side d_u, shape (rows*cols, 2)."""
    pts = [((c + 0.5 * (r % 2)) * d_u, r * H * d_u) for r in range(rows) for c in range(cols)]
    return np.array(pts)


def rigid(points: np.ndarray, angle: float, shift: tuple[float, float]) -> np.ndarray:
    rot = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    return points @ rot.T + np.asarray(shift)


def brute_selection(pos: np.ndarray, sr: float) -> tuple[np.ndarray, np.ndarray]:
    n = len(pos)
    i1 = np.full(n, -1)
    i2 = np.full(n, -1)
    for i in range(n):
        d = np.hypot(*(pos - pos[i]).T)
        rows = np.flatnonzero((d <= sr) & (np.arange(n) != i))
        # A robot that senses one robot holds still: the aggregation law selects nobody.
        picked = select_pair(pos[rows] - pos[i])
        if picked is not None:
            i1[i], i2[i] = rows[picked[0]], rows[picked[1]]
    return i1, i2


def test_equilateral_triangle_has_zero_error() -> None:
    tri = np.array([[0.0, 0.0], [10.0, 0.0], [5.0, 10.0 * H]])
    fm = m.frame_metrics(tri, sr=20.0, d_u=10.0)
    assert fm.n == 3
    assert fm.neighbour_error == pytest.approx(0.0, abs=1e-12)
    assert fm.max_side_error == pytest.approx(0.0, abs=1e-12)
    assert fm.edges_within == 1.0
    assert fm.aggregations == 1
    assert fm.min_distance == pytest.approx(10.0)


def test_stretched_triangle_errors_are_derived() -> None:
    # Right triangle with legs 10 and 12, hypotenuse sqrt(244); d_u = 10.
    tri = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 12.0]])
    i1, i2 = m.select_neighbours(tri, sr=50.0)
    assert list(i1) == [1, 0, 0]  # robot 2's nearest is 0 (12 < sqrt(244))
    sides = m.triangle_sides(tri, i1, i2)
    for row in sides:  # every robot's triangle is the same triangle
        assert sorted(row) == pytest.approx(sorted([10.0, 12.0, math.sqrt(244.0)]))
    fm = m.frame_metrics(tri, sr=50.0, d_u=10.0)
    assert fm.max_side_error == pytest.approx(math.sqrt(244.0) / 10.0 - 1.0)
    assert fm.mean_side_error == pytest.approx((0.0 + 0.2 + math.sqrt(244.0) / 10.0 - 1.0) / 3)
    # Edges {0,1}=10 (in), {0,2}=12 (out), {1,2}=sqrt(244) (out): one of three within 5%.
    assert fm.edges_within == pytest.approx(1.0 / 3.0)


def test_two_far_clusters_are_two_aggregations() -> None:
    tri = np.array([[0.0, 0.0], [4.0, 0.0], [2.0, 4.0 * H]])
    both = np.concatenate([tri, tri + np.array([100.0, 0.0])])
    assert m.count_aggregations(both, link=8.0) == 2
    assert list(m.aggregation_labels(both, 8.0)) == [0, 0, 0, 1, 1, 1]
    assert m.frame_metrics(both, sr=20.0, d_u=4.0).aggregations == 2


def test_aggregation_rule_separates_decoupled_groups() -> None:
    # Two unit triangles (d_u = 3), the second 1.3·d_u above the first's apex: neither selects
    # across (each robot's s1, s2 are its own triangle), so two aggregations, where the 2·d_u
    # distance rule (link 6) merges them into one.
    tri = np.array([[0.0, 0.0], [3.0, 0.0], [1.5, 3.0 * H]])
    top = tri * np.array([1.0, -1.0]) + np.array([0.0, 2 * 3.0 * H + 1.3 * 3.0])
    pos = np.concatenate([tri, top])
    assert m.aggregations(pos, sr=20.0, d_u=3.0) == 2
    assert m.count_aggregations(pos, link=6.0) == 1
    assert m.frame_metrics(pos, sr=20.0, d_u=3.0).aggregations == 2


def test_aggregation_rule_joins_contacts_and_selected_pairs() -> None:
    # A rhombus of two triangles touching along a side: one aggregation. A fifth robot 1.5·d_u
    # from the nearest robot is farther than the contact distance but selects into the group.
    rhombus = np.array([[0.0, 0.0], [3.0, 0.0], [1.5, 3.0 * H], [1.5, -3.0 * H]])
    assert m.aggregations(rhombus, sr=20.0, d_u=3.0) == 1
    straggler = np.concatenate([rhombus, [[7.5, 0.0]]])
    assert m.count_aggregations(straggler, link=1.1 * 3.0) == 2
    assert m.aggregations(straggler, sr=20.0, d_u=3.0) == 1
    alone = np.concatenate([rhombus, [[40.0, 0.0]]])  # beyond SR: nobody to select
    assert m.aggregations(alone, sr=20.0, d_u=3.0) == 2


def test_link_distance_is_inclusive_and_chains() -> None:
    chain = np.array([[0.0, 0.0], [8.0, 0.0], [16.0, 0.0], [24.5, 0.0]])
    assert m.count_aggregations(chain, link=8.0) == 2  # 0-1-2 chained, 3 is 8.5 away
    assert m.count_aggregations(chain, link=8.5) == 1


def test_lattice_is_perfect() -> None:
    pos = lattice(4, 5, 3.0)
    fm = m.frame_metrics(pos, sr=20.0, d_u=3.0)
    assert fm.neighbour_error == pytest.approx(0.0, abs=1e-9)
    assert fm.max_side_error == pytest.approx(0.0, abs=1e-9)
    assert fm.edges_within == 1.0
    assert fm.aggregations == 1


def test_selection_respects_sensing_range() -> None:
    pos = np.array([[0.0, 0.0], [5.0, 0.0], [0.0, 30.0]])
    # Each robot senses at most one other: the law holds still and selects nobody.
    i1, i2 = m.select_neighbours(pos, sr=20.0)
    assert list(i1) == [-1, -1, -1] and list(i2) == [-1, -1, -1]
    i1, i2 = m.select_neighbours(pos, sr=30.0)  # exactly at SR is sensed
    # Robot 0 senses 1 (5) and 2 (30, exactly SR); 1 and 2 are 30.4 apart: each senses only 0.
    assert list(i1) == [1, -1, -1] and list(i2) == [2, -1, -1]
    fm = m.frame_metrics(pos, sr=20.0, d_u=5.0)
    assert math.isnan(fm.max_side_error)  # nobody has two neighbours: no triangle
    assert math.isnan(fm.neighbour_error)  # and the law selects no neighbour at all
    assert math.isnan(fm.edges_within)


def test_isolated_robots_make_convergence_impossible() -> None:
    times = np.arange(0.0, 20.0, 0.5)
    pos = np.broadcast_to(np.array([[0.0, 0.0], [50.0, 0.0]]), (len(times), 2, 2))
    run_curves = m.curves(times, pos, sr=20.0, d_u=5.0)
    assert np.isnan(run_curves.neighbour_error).all()
    assert m.converged_at(run_curves) is None


def test_adversarial_s2_far_in_candidate_order() -> None:
    # s1 at (1, 0); twenty robots crowd near the origin's far side, but the best s2 lies next to
    # s1 at distance 5 (path 5 + 4.1 vs > 10 for the crowd). With k=2, certification must grow.
    crowd = np.array([[-3.0 - 0.01 * j, 3.0 + 0.3 * j] for j in range(20)])
    pos = np.concatenate([[[0.0, 0.0], [1.0, 0.0], [5.0, 0.3]], crowd])
    i1, i2 = m.select_neighbours(pos, sr=50.0, k=2)
    b1, b2 = brute_selection(pos, 50.0)
    assert (i1 == b1).all() and (i2 == b2).all()


def test_minimum_distance_and_clearance() -> None:
    pos = np.array([[0.0, 0.0], [3.0, 4.0], [10.0, 0.0]])
    assert m.min_pairwise_distance(pos) == pytest.approx(5.0)
    obstacles = np.array([[10.0, 3.0, 2.0], [0.0, -1.0, 2.0]])
    clear = m.obstacle_clearance(pos, obstacles)
    assert clear.shape == (3, 2)
    assert clear[2, 0] == pytest.approx(1.0)
    assert clear[0, 1] == pytest.approx(-1.0)  # robot 0 is 1 inside the second disc
    assert m.min_obstacle_clearance(pos, obstacles) == pytest.approx(-1.0)
    assert m.min_obstacle_clearance(pos, np.zeros((0, 3))) == math.inf


def test_centroid_distance_ignores_absent_rows() -> None:
    pos = np.array([[0.0, 0.0], [2.0, 0.0], [np.nan, np.nan]])
    assert m.centroid_distance(pos, [1.0, 4.0]) == pytest.approx(4.0)
    assert m.frame_metrics(pos, 10.0, 2.0, target=[1.0, 4.0]).n == 2


def test_time_to_converge_needs_the_final_window() -> None:
    t = np.arange(0.0, 10.0, 1.0)  # 0..9
    ok = np.array([0, 1, 1, 0, 1, 1, 1, 1, 1, 1], dtype=bool)
    assert m.time_to_converge(t, ok, window=5.0) == 4.0
    assert m.time_to_converge(t, ok, window=5.5) is None  # only 5 s left after t=4
    ok[-1] = False
    assert m.time_to_converge(t, ok, window=0.0) is None  # out of tolerance at the end
    assert m.time_to_converge(t, np.ones(10, bool), window=9.0) == 0.0


def test_curves_track_a_converging_triangle() -> None:
    target = np.array([[0.0, 0.0], [10.0, 0.0], [5.0, 10.0 * H]])
    start = np.array([[0.0, 0.0], [16.0, 0.0], [5.0, 2.0]])
    times = np.linspace(0.0, 10.0, 101)
    alpha = np.clip(times / 5.0, 0.0, 1.0)[:, None, None]  # straight-line blend, done at t=5
    run = (1 - alpha) * start + alpha * target
    run_curves = m.curves(times, run, sr=50.0, d_u=10.0)
    assert run_curves.neighbour_error[0] > 0.05
    assert run_curves.neighbour_error[-1] == pytest.approx(0.0, abs=1e-9)
    first_ok = times[np.flatnonzero(run_curves.neighbour_error <= 0.05)[0]]
    assert m.converged_at(run_curves, tol=0.05, window=2.0) == first_ok
    assert 4.0 < first_ok <= 5.0
    assert (run_curves.aggregations == 1).all()


@given(st.integers(2, 5), st.integers(2, 5), st.floats(0.5, 20.0),
       st.floats(0.0, 2 * math.pi), st.floats(-1e3, 1e3), st.floats(-1e3, 1e3))
def test_property_rigid_lattice_is_perfect(rows: int, cols: int, d_u: float, angle: float,
                                           dx: float, dy: float) -> None:
    pos = rigid(lattice(rows, cols, d_u), angle, (dx, dy))
    fm = m.frame_metrics(pos, sr=2.5 * d_u, d_u=d_u)
    assert fm.neighbour_error < 1e-6
    assert fm.max_side_error < 1e-6
    assert fm.edges_within == 1.0
    assert fm.aggregations == 1
    assert fm.min_distance == pytest.approx(d_u, rel=1e-9)


@given(st.integers(2, 40), st.floats(1.0, 30.0), st.integers(0, 2**32 - 1),
       st.integers(2, 8))
def test_property_selection_matches_per_robot_rule(n: int, sr: float, seed: int, k: int) -> None:
    pos = np.random.default_rng(seed).uniform(0.0, 25.0, (n, 2))
    i1, i2 = m.select_neighbours(pos, sr, k=k)
    b1, b2 = brute_selection(pos, sr)
    assert (i1 == b1).all() and (i2 == b2).all()


@given(st.integers(1, 6), st.integers(1, 6), st.integers(0, 2**32 - 1))
def test_property_far_clusters_count(clusters: int, size: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    blobs = [rng.uniform(0.0, 3.0, (size, 2)) + np.array([100.0 * c, 0.0])
             for c in range(clusters)]
    pos = np.concatenate(blobs)
    assert m.count_aggregations(pos, link=10.0) == clusters  # diameter < 3*sqrt2 < link
    brute = min(np.hypot(*(a - b)) for i, a in enumerate(pos) for b in pos[i + 1:]) \
        if len(pos) > 1 else math.inf
    assert m.min_pairwise_distance(pos) == pytest.approx(brute)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_selection_agrees_with_the_simulators_law(seed: int) -> None:
    from world.batch import BatchSim
    from world.scenario import load

    sim = BatchSim(load("fig6"), seed, n=60)  # dense: K-nearest cuts and certification happen
    for _ in range(3):
        law = sim.decide_all()
        i1, i2 = m.select_neighbours(sim.positions, sim.sr)
        assert np.array_equal(law.i1, i1) and np.array_equal(law.i2, i2)
        sim.step()


@pytest.mark.parametrize("seed", [0, 1])
def test_flocking_selection_is_the_flocking_laws(seed: int) -> None:
    # tfa report measures the edges the scenario's own law controls: SA_d and the virtual s1.
    from world.batch import BatchSim
    from world.scenario import load

    sim = BatchSim(load("fig9b"), seed)
    differs = False
    for _ in range(20):
        law = sim.decide_all()
        i1, i2 = m.select_neighbours(sim.positions, sim.sr, params=sim.params, target=sim.target)
        assert np.array_equal(law.i1, i1) and np.array_equal(law.i2, i2)
        a1, _ = m.select_neighbours(sim.positions, sim.sr)
        differs |= not np.array_equal(a1, i1)
        sim.step()
    assert differs  # the flocking selection is not the aggregation rule under another name

