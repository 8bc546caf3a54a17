"""agents.tfa.goal_position: agreement with the paper's pseudo-code, geometry, equivariance."""

from __future__ import annotations

import doctest
import math

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st
from paper_literal import calculate_pg

import agents.avoidance
import agents.controller
import agents.neighbours
import agents.tfa
import agents.vec
from agents.tfa import goal_position

coord = st.floats(-40, 40, allow_nan=False, allow_infinity=False)
point = st.tuples(coord, coord)
d_u = st.floats(0.5, 20, allow_nan=False)
#: Multiplies the longest side / 2 to give a d_u for which the configuration is regular.
regular_factor = st.floats(1.0 + 1e-6, 4.0, allow_nan=False)


def _regular_du(s1: tuple[float, float], s2: tuple[float, float], factor: float) -> float:
    longest = max(math.dist(s1, s2), math.hypot(*s1), math.hypot(*s2))
    return max(longest / 2 * factor, 1e-3)


#: Neighbours closer than this (units) make a degenerate segment for these properties.
MIN_GAP = 1e-6


def _side(s1: tuple[float, float], s2: tuple[float, float]) -> float:
    """Signed distance of the origin from the line s1 s2 (inf when degenerate).

    Degenerate: the neighbours coincide or are under ``MIN_GAP`` apart. The segment's direction
    is then set by rounding (a shift of |x| <= 80 moves a point by up to 1e-14, which turns a
    1e-9 segment by 1e-5 rad), and under ~1.5e-154 ``agents.vec.norm`` reads it as coincident,
    where the law takes the vertical-segment convention: the goal is discontinuous there, so
    the equivariance and side properties do not hold and are not tested (e.g. q1 = (0, 0),
    q2 = (-2.7e-230, 0), robot at (0, 1)). ``test_agrees_with_literal_pseudocode``
    keeps its own, wider 1e-3 gap.
    """
    seg = np.subtract(s2, s1)
    length = math.hypot(*seg)
    if length < MIN_GAP:
        return math.inf
    return _cross(seg, -np.asarray(s1)) / length


def _cross(a: np.ndarray, b: np.ndarray) -> float:
    return float(a[0] * b[1] - a[1] * b[0])


@given(point, point, st.one_of(d_u, regular_factor.map(lambda f: -f)), st.booleans())
def test_agrees_with_literal_pseudocode(s1, s2, du, any_side):
    """Away from exact collinearity and near-axis rounding, both give the same p_g.

    A negative ``du`` draw is a factor that makes the configuration regular, so both branches of
    the pseudo-code are exercised often.
    """
    if du < 0:
        du = _regular_du(s1, s2, -du)
    # A side of exactly 2·d_u is a tie between the centroid and the apex that rounding decides;
    # the two implementations compute lengths differently, so such ties are left out.
    sides = (math.dist(s1, s2), math.hypot(*s1), math.hypot(*s2))
    assume(all(abs(side - 2 * du) > 1e-9 * (1 + side) for side in sides))
    assume(math.dist(s1, s2) > 1e-3)
    assume(abs(_side(s1, s2)) > 1e-6 * (1 + math.hypot(*s1) + math.hypot(*s2)))
    rule = "any_side" if any_side else "neighbour_side"
    got = goal_position(s1, s2, du, rule)
    want = calculate_pg(s1, s2, du, any_side)
    np.testing.assert_allclose(got, want, rtol=1e-7, atol=1e-7 * (1 + du))


@pytest.mark.parametrize(("s1", "s2"), [
    ((6.0, 0.0), (-6.0, 0.0)),     # horizontal through the robot
    ((0.0, 6.0), (0.0, -6.0)),     # vertical through the robot
    ((3.0, 3.0), (-3.0, -3.0)),    # k > 0 through the robot
    ((3.0, -3.0), (-3.0, 3.0)),    # k < 0 through the robot
    ((4.0, 0.0), (9.0, 0.0)),      # collinear, both on one side
    ((2.0, 4.0), (2.0, 4.0)),      # coincident neighbours
    ((-2.0, 4.0), (-2.0, 4.0)),
])
def test_collinear_and_degenerate_match_pseudocode(s1, s2):
    """The documented side for exact collinearity is the pseudo-code's ELSE branch."""
    np.testing.assert_allclose(goal_position(s1, s2, 10.0), calculate_pg(s1, s2, 10.0),
                               atol=1e-12)


def test_vertical_segment_has_no_division():
    with np.errstate(all="raise"):
        got = goal_position([[5.0, 3.0], [5.0, 3.0]], [[5.0, -3.0], [5.0, -3.0]], 4.0)
    np.testing.assert_allclose(got, [[5.0 - math.sqrt(7.0), 0.0]] * 2)


@given(point, point, regular_factor)
def test_regular_apex_is_d_u_from_both_neighbours(s1, s2, factor):
    du = _regular_du(s1, s2, factor)
    g = goal_position(s1, s2, du)
    assert math.dist(g, s1) == pytest.approx(du, rel=1e-9, abs=1e-9)
    assert math.dist(g, s2) == pytest.approx(du, rel=1e-9, abs=1e-9)


@given(point, point, regular_factor)
def test_apex_is_on_the_robots_side(s1, s2, factor):
    du = _regular_du(s1, s2, factor)
    side = _side(s1, s2)
    assume(math.isfinite(side) and abs(side) > 1e-6)
    g = goal_position(s1, s2, du)
    seg = np.subtract(s2, s1)
    apex_side = _cross(seg, g - np.asarray(s1)) / math.hypot(*seg)
    assert apex_side * side >= -1e-9


@given(point, point, d_u)
def test_irregular_gives_centroid(s1, s2, du):
    assume(max(math.dist(s1, s2), math.hypot(*s1), math.hypot(*s2)) > 2 * du * (1 + 1e-9))
    np.testing.assert_allclose(goal_position(s1, s2, du), np.add(s1, s2) / 3, atol=1e-12)


@given(point, point, d_u, st.floats(-math.pi, math.pi))
def test_rotation_equivariance(s1, s2, du, angle):
    """Rotating the neighbours about the robot rotates p_g (robot not collinear)."""
    side = _side(s1, s2)
    assume(math.isfinite(side) and abs(side) > 1e-6)
    c, s = math.cos(angle), math.sin(angle)
    rot = np.array([[c, -s], [s, c]])
    got = goal_position(rot @ s1, rot @ s2, du)
    np.testing.assert_allclose(got, rot @ goal_position(s1, s2, du), atol=1e-8 * (1 + du))


@given(point, point, point, point, d_u)
def test_translation_equivariance(p_i, q1, q2, shift, du):
    """World-frame goal p_i + g(q1 - p_i, q2 - p_i) moves with the swarm."""
    p_i, q1, q2, shift = map(np.asarray, (p_i, q1, q2, shift))
    side = _side(tuple(q1 - p_i), tuple(q2 - p_i))
    assume(math.isfinite(side) and abs(side) > 1e-6)

    def world_goal(pi: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return pi + goal_position(a - pi, b - pi, du)

    moved = world_goal(p_i + shift, q1 + shift, q2 + shift)
    np.testing.assert_allclose(moved, world_goal(p_i, q1, q2) + shift, atol=1e-7 * (1 + du))


@given(st.integers(1, 5), st.integers(0, 3), st.data())
def test_broadcasts_over_leading_axes(a, b, data):
    shape = (a, b, 2)
    flat = st.lists(coord, min_size=a * b * 2, max_size=a * b * 2)
    s1 = np.asarray(data.draw(flat)).reshape(shape)
    s2 = np.asarray(data.draw(flat)).reshape(shape)
    du = np.full((a, b), 7.0)
    batch = goal_position(s1, s2, du)
    assert batch.shape == shape
    for i in range(a):
        for j in range(b):
            np.testing.assert_array_equal(batch[i, j], goal_position(s1[i, j], s2[i, j], 7.0))


def test_unknown_rule_is_an_error():
    with pytest.raises(ValueError, match="irregular_rule"):
        goal_position([1, 0], [0, 1], 1.0, "sometimes")  # type: ignore[arg-type]


def test_rules_differ_only_when_a_robot_side_is_long():
    s1, s2 = (25.0, 0.0), (25.0, 5.0)  # |s1 s2| = 5 <= 20 but |s1| > 20
    assert not np.allclose(goal_position(s1, s2, 10.0, "any_side"),
                           goal_position(s1, s2, 10.0, "neighbour_side"))
    np.testing.assert_allclose(goal_position(s1, s2, 10.0, "any_side"), (50 / 3, 5 / 3))


@pytest.mark.parametrize("module", [agents.tfa, agents.neighbours, agents.avoidance,
                                    agents.controller, agents.vec])
def test_docstring_examples(module):
    result = doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0
    assert result.failed == 0
