"""agents.neighbours: the scalar rule with pruning, the batch form, and the pruning certificate."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from agents.neighbours import pair_costs, prune_certified, select_pair, select_pairs


def best_path(points: np.ndarray) -> float:
    """The law's best path |p_s2| + |p_s2 - p_s1| over one candidate set (inf without s2)."""
    _, i2, _, total = pair_costs(points[None], np.ones((1, len(points)), bool))
    return float(total[0, i2[0]]) if i2[0] >= 0 else float("inf")

# Integer-valued coordinates produce many exact ties, which is where tie-breaking can differ.
grid_points = arrays(np.float64, st.tuples(st.integers(0, 12), st.just(2)),
                     elements=st.integers(-6, 6).map(float))
# Nanometre resolution: agents.vec.norm reads lengths under ~1e-150 as 0 (documented there).
real_points = arrays(np.float64, st.tuples(st.integers(0, 12), st.just(2)),
                     elements=st.floats(-50, 50, allow_nan=False).map(lambda x: round(x, 9)))


def brute_force(points: np.ndarray) -> tuple[int, int] | None:
    """The paper's rule by exhaustive search, lowest index on ties."""
    if len(points) < 2:
        return None
    dist = [math.hypot(*p) for p in points]
    i1 = min(range(len(points)), key=lambda i: (dist[i], i))
    totals = [(dist[j] + math.dist(points[j], points[i1]), j)
              for j in range(len(points)) if j != i1]
    return i1, min(totals)[1]


@given(st.one_of(grid_points, real_points))
def test_select_pair_matches_exhaustive_search(points):
    assert select_pair(points) == brute_force(points)


@given(st.one_of(grid_points, real_points))
def test_batch_form_matches_scalar(points):
    i1, i2 = select_pairs(points[None], np.ones((1, len(points)), bool))
    expected = select_pair(points)
    got = None if i2[0] < 0 else (int(i1[0]), int(i2[0]))
    assert got == expected


@given(st.lists(st.one_of(grid_points, real_points), min_size=1, max_size=6), st.data())
def test_batch_with_padding_and_masks(sets, data):
    """Padded rows and masked-out candidates never change a robot's selection."""
    k = max(len(s) for s in sets) + 2
    pts = np.full((len(sets), k, 2), 1e9)  # padding values that would win if they counted
    valid = np.zeros((len(sets), k), bool)
    keep_lists = []
    for r, s in enumerate(sets):
        keep = np.asarray(data.draw(st.lists(st.booleans(), min_size=len(s), max_size=len(s))),
                          dtype=bool)
        pts[r, :len(s)] = s
        valid[r, :len(s)] = keep
        keep_lists.append(np.flatnonzero(keep))
    i1, i2 = select_pairs(pts, valid)
    for r, s in enumerate(sets):
        idx = keep_lists[r]
        want = select_pair(s[idx])
        if want is None:
            assert i2[r] == -1
            assert i1[r] == (idx[0] if len(idx) == 1 else -1)
        else:
            assert (int(i1[r]), int(i2[r])) == (int(idx[want[0]]), int(idx[want[1]]))


@given(real_points.filter(lambda p: len(p) >= 2), st.integers(2, 12))
def test_certified_cut_is_exact(points, k):
    """Selecting among the k nearest is exact whenever prune_certified says so.

    The cut is listed in increasing body index, as every caller must list candidates: ties are
    broken by the position in the candidate list.
    """
    dist = np.hypot(points[:, 0], points[:, 1])
    order = np.argsort(dist, kind="stable")
    cut = np.sort(order[:k])
    cut_radius = dist[order[k]] if len(points) > k else np.inf
    i1, i2 = select_pairs(points[cut][None], np.ones((1, len(cut)), bool))
    if prune_certified(best_path(points[cut]), cut_radius):
        full = brute_force(points)
        assert (int(cut[i1[0]]), int(cut[i2[0]])) == full


def test_true_s2_beyond_the_nearest_few():
    """An adversarial set: s2 is the 6th nearest, behind five decoys far from s1."""
    s1 = [1.0, 0.0]
    decoys = [[-2.0 - 0.1 * i, 0.5 * i] for i in range(5)]  # near the robot, far from s1
    winner = [2.9, 0.0]                                       # farther, but on the way to s1
    points = np.array([s1, *decoys, winner])
    assert select_pair(points) == (0, 6)
    i1, i2 = select_pairs(points[None], np.ones((1, 7), bool))
    assert (i1[0], i2[0]) == (0, 6)
    # Cutting at the 4 nearest finds a decoy, and the certificate refuses it.
    dist = np.hypot(points[:, 0], points[:, 1])
    order = np.argsort(dist, kind="stable")
    cut = order[:4]
    _, c2 = select_pairs(points[cut][None], np.ones((1, 4), bool))
    assert int(cut[c2[0]]) != 6
    assert not prune_certified(best_path(points[cut]), dist[order[4]])


def test_fewer_than_two():
    assert select_pair(np.zeros((0, 2))) is None
    assert select_pair([[1.0, 1.0]]) is None
    i1, i2 = select_pairs(np.zeros((3, 0, 2)), np.zeros((3, 0), bool))
    assert (i1 == -1).all() and (i2 == -1).all()
