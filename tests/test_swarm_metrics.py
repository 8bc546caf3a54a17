"""world.swarm_metrics: the field's metrics on configurations that can be checked by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from world import swarm_metrics as sm


def test_collisions_count_onsets_and_time() -> None:
    """Two robots of radius 0.5: apart, touching (not a collision), overlapping for two frames,
    apart, overlapping again: two onsets, 2 s of collision (frames 1 s apart)."""
    gaps = [2.0, 1.0, 0.9, 0.5, 1.5, 0.99]
    pos = np.array([[[0.0, 0.0], [g, 0.0]] for g in gaps])
    times = np.arange(len(gaps), dtype=float)
    assert sm.collisions(times, pos, 0.5) == (2, 3.0)
    assert sm.collisions(times, pos, 0.0) == (0, 0.0)


def test_safety_is_one_minus_the_colliding_fraction_and_min_distance_beside() -> None:
    pos = np.array([[[0.0, 0.0], [0.5, 0.0], [5.0, 0.0], [10.0, 0.0]]])
    c = sm.swarm_curves([0.0], pos, None, 0.5, 20.0, 5.0)
    assert c.colliding[0] == 1
    assert c.safety[0] == pytest.approx(1 - 1 / 6)
    assert c.min_distance[0] == pytest.approx(0.5)
    assert math.isnan(c.order[0])


def test_order_union_and_connectivity() -> None:
    pos = np.array([[0.0, 0.0], [1.0, 0.0], [10.0, 0.0]])
    vel = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 0.0]])
    links = np.array([[0, 1]])
    # Robots 0 and 1 are at right angles (cos 0); robot 2 is alone and counts 1.
    assert sm.order(vel, links) == pytest.approx(1 / 3)
    assert sm.order(np.zeros((3, 2)), links) != sm.order(np.zeros((3, 2)), links)  # NaN
    union, conn = sm.union_and_connectivity(3, links)
    assert union == pytest.approx(0.5) and conn == pytest.approx(0.0)
    # A path of three: Laplacian eigenvalues 0, 1, 3; lambda_2 / n = 1/3.
    union, conn = sm.union_and_connectivity(3, np.array([[0, 1], [1, 2]]))
    assert union == 1.0 and conn == pytest.approx(1 / 3)
    c = sm.swarm_curves([0.0], pos[None], vel[None], 0.0, 2.0, 1.0)
    assert c.union[0] == pytest.approx(0.5) and c.order[0] == pytest.approx(1 / 3)


def test_deviation_energy_of_a_lattice_and_of_a_stretched_pair() -> None:
    tri = np.array([[0.0, 0.0], [2.0, 0.0], [1.0, math.sqrt(3)]])
    assert sm.deviation_energy(tri, 2.0) == pytest.approx(0.0, abs=1e-12)
    pair = np.array([[0.0, 0.0], [2.2, 0.0]])  # within 1.2·d = 2.4: one edge, error 0.2
    assert sm.deviation_energy(pair, 2.0) == pytest.approx(2 * 0.04 / 2 / 4.0)
    assert sm.deviation_energy(np.array([[0.0, 0.0], [3.0, 0.0]]), 2.0) == 0.0


def test_absent_robots_are_left_out() -> None:
    pos = np.array([[[0.0, 0.0], [np.nan, np.nan], [0.2, 0.0]]])
    c = sm.swarm_curves([0.0], pos, None, 0.5, 20.0, 1.0)
    assert c.colliding[0] == 1 and c.safety[0] == 0.0
    summary = sm.summary(c, *sm.collisions([0.0], pos, 0.5))
    assert summary["collisions"] == 1 and summary["min_pair_distance"] == pytest.approx(0.2)
