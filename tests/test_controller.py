"""agents.avoidance and agents.controller: Eq. (1)-(2), speed models, modes, no overshoot."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from agents.avoidance import ramp, repulsion
from agents.controller import BACK, Observation, Params, decide, decide_batch, nominal_batch
from agents.tfa import goal_position

pts = arrays(np.float64, st.tuples(st.integers(0, 8), st.just(2)),
             elements=st.floats(-30, 30, allow_nan=False))


def test_ramp():
    np.testing.assert_array_equal(ramp([-1.0, 0.0, 0.5]), [0.0, 0.0, 0.5])


def test_repulsion_equation_one():
    # Obstacle point 1 north of the robot, margin 4: |v_r| = 1 - 1/4, pointing south.
    np.testing.assert_allclose(repulsion([[0.0, 1.0]], 4.0), [0.0, -0.75])
    # Beyond the margin: nothing.
    np.testing.assert_array_equal(repulsion([[0.0, 5.0]], 4.0), [0.0, 0.0])
    # Touching (distance -> 0): magnitude -> 1.
    np.testing.assert_allclose(np.hypot(*repulsion([[1e-9, 0.0]], 4.0)), 1.0, atol=1e-8)
    # Two obstacles sum.
    np.testing.assert_allclose(repulsion([[1.0, 0.0], [-2.0, 0.0]], 4.0), [-0.75 + 0.5, 0.0])


@given(arrays(np.float64, (5, 2), elements=st.floats(-10, 10, allow_nan=False)),
       st.floats(0.1, 10))
# Squared lengths of ~6.7e-318, subnormal: agents.vec.norm reads them as 0, the bound must hold.
@example(np.full((5, 2), 1.83129165e-159), 1.0)
def test_each_repulsion_term_is_bounded_and_points_away(points, margin):
    for p in points:
        v = repulsion(p[None], margin)
        assert np.hypot(*v) <= 1.0 + 1e-12
        assert np.dot(v, p) <= 1e-12


def test_repulsion_masks_padding():
    got = repulsion([[[1.0, 0.0], [0.0, 1.0]]], 4.0, valid=[[True, False]])
    np.testing.assert_allclose(got, [[-0.75, 0.0]])


def test_aggregation_with_fewer_than_two_neighbours_holds_still():
    params = Params(d_u=5.0)
    np.testing.assert_array_equal(decide(Observation(), params), [0.0, 0.0])
    np.testing.assert_array_equal(
        decide(Observation(neighbours=np.array([[3.0, 0.0]])), params), [0.0, 0.0])


@given(pts, st.sampled_from(["constant", "proportional"]), st.floats(0.01, 1.0),
       st.floats(0.1, 5.0))
def test_never_overshoots_goal_and_respects_v_max(neighbours, model, period, v_max):
    """Held for one period, the command moves the robot at most to p_g, never beyond."""
    params = Params(d_u=5.0, speed_model=model, period=period, v_max=v_max)
    out = decide_batch(neighbours[None], np.ones((1, len(neighbours)), bool),
                       np.zeros((1, 0, 2)), np.zeros((1, 0), bool), None, params)
    v = out.velocity[0]
    step = v * period
    goal = out.goal[0]
    assert np.hypot(*v) <= v_max * (1 + 1e-12)
    assert np.hypot(*step) <= np.hypot(*goal) * (1 + 1e-9) + 1e-12
    if np.hypot(*step) > 0:  # moving along p_g
        cos = np.dot(step, goal) / (np.hypot(*step) * np.hypot(*goal))
        assert cos == pytest.approx(1.0, abs=1e-9)


def test_constant_speed_is_unit_until_close():
    params = Params(d_u=10.0, v_max=1.0, period=0.1)
    far = Observation(neighbours=np.array([[30.0, 0.0], [30.0, 5.0]]))  # irregular: centroid
    v = decide(far, params)
    assert np.hypot(*v) == pytest.approx(1.0)
    np.testing.assert_allclose(v / np.hypot(*v), np.array([60.0, 5.0]) / math.hypot(60, 5))


def test_proportional_slows_near_goal():
    params = Params(d_u=10.0, speed_model="proportional", gain=0.5, v_max=1.0, period=0.1)
    nb = np.array([[10.0, 0.0], [5.0, 8.0]])
    goal = goal_position(nb[0], nb[1], 10.0)
    v = decide(Observation(neighbours=nb), params)
    assert np.hypot(*v) == pytest.approx(min(1.0, 0.5 * np.hypot(*goal)))


def test_flocking_three_cases():
    params = Params(d_u=4.0, mode="flock", v_max=1.0, period=0.1, virtual_distance=6.0)
    target = np.array([100.0, 0.0])
    # None ahead (one behind): head for the target at full speed.
    v = decide(Observation(neighbours=np.array([[-3.0, 0.0]]), target=target), params)
    np.testing.assert_allclose(v, [1.0, 0.0])
    # Exactly one ahead: virtual s1 at 6 along the flocking direction, s2 that robot.
    lone = np.array([3.0, 1.0])
    v = decide(Observation(neighbours=np.array([lone, [-2.0, 0.0]]), target=target), params)
    goal = goal_position([6.0, 0.0], lone, 4.0)
    np.testing.assert_allclose(v, goal / np.hypot(*goal))
    # Two or more ahead: TFA among those ahead only (the one behind is ignored).
    ahead = np.array([[2.0, 1.0], [3.0, -2.0], [-1.0, 0.0]])
    v = decide(Observation(neighbours=ahead, target=target), params)
    goal = goal_position(ahead[0], ahead[1], 4.0)
    np.testing.assert_allclose(v, goal / np.hypot(*goal) * min(1.0, np.hypot(*goal) / 0.1))


def test_flocking_without_target_falls_back_to_aggregation():
    params = Params(d_u=4.0, mode="flock")
    nb = np.array([[2.0, 1.0], [3.0, -2.0]])
    np.testing.assert_array_equal(decide(Observation(neighbours=nb), params),
                                  decide(Observation(neighbours=nb), Params(d_u=4.0)))


def test_robot_driving_into_obstacle_at_full_speed_stops_at_contact():
    """Paper V.B: at contact the repulsion cancels a unit velocity toward the obstacle."""
    params = Params(d_u=4.0, mode="flock", v_max=1.0, margin=3.0, period=0.1)
    obs = Observation(obstacles=np.array([[1e-9, 0.0]]), target=np.array([50.0, 0.0]))
    np.testing.assert_allclose(decide(obs, params), [0.0, 0.0], atol=1e-8)


def test_decide_equals_decide_batch_row():
    rng = np.random.default_rng(3)
    params = Params(d_u=3.0, mode="flock", margin=2.0)
    nb = rng.uniform(-10, 10, (4, 6, 2))
    ob = rng.uniform(-3, 3, (4, 2, 2))
    tg = rng.uniform(-50, 50, (4, 2))
    batch = decide_batch(nb, np.ones((4, 6), bool), ob, np.ones((4, 2), bool), tg, params)
    for r in range(4):
        one = decide(Observation(neighbours=nb[r], obstacles=ob[r], target=tg[r]), params)
        np.testing.assert_array_equal(one, batch.velocity[r])


@pytest.mark.parametrize(("field", "value"), [("d_u", 0.0), ("v_max", -1.0), ("period", math.nan),
                                              ("mode", "swim"), ("speed_model", "warp")])
def test_params_reject_bad_values(field, value):
    with pytest.raises(ValueError, match=field):
        Params(**{"d_u": 1.0, field: value})


def test_settle_holds_a_robot_whose_goal_is_within_the_rest_tolerance():
    """Two neighbours 1 apart, the apex 0.03 d_u away: the paper's law steps onto it, settle
    (default tolerance 0.04 d_u) holds; a goal 0.05 d_u away is still taken."""
    apex = np.array([0.0, math.sqrt(3) / 2])
    for off, moves in ((0.03, False), (0.05, True)):
        nb = np.array([[-0.5, 0.0], [0.5, 0.0]]) - apex + [0.0, off]
        paper = decide(Observation(neighbours=nb), Params(d_u=1.0))
        settle = decide(Observation(neighbours=nb), Params(d_u=1.0, arrival="settle"))
        assert np.hypot(*paper) > 0
        assert bool(np.hypot(*settle) > 0) is moves
        if moves:  # half-way in one period (SETTLE_STEP), where the paper steps all the way
            np.testing.assert_allclose(settle, 0.5 * paper, rtol=1e-12)


def test_settle_holds_a_step_that_the_next_period_would_undo():
    """From here the pair is (s1 = the robot 0.94 away, ...); one step on, another robot is
    nearest and the law drives back: the paper's law makes that two-tick back-and-forth,
    settle holds still."""
    nb = np.array([[-0.16, 1.29], [0.93, 0.31], [-0.8, 0.49]])
    paper, settle = Params(d_u=1.0), Params(d_u=1.0, arrival="settle", rest_tolerance=0.0)
    v = decide(Observation(neighbours=nb), paper)
    back = decide(Observation(neighbours=nb - v * paper.period), paper)
    assert back @ v < -0.5 * (v @ v)
    np.testing.assert_array_equal(decide(Observation(neighbours=nb), settle), [0.0, 0.0])


@given(pts, st.sampled_from(["aggregate", "flock"]))
def test_settle_either_takes_the_papers_step_or_holds(neighbours, mode):
    """Without obstacles settle changes only whether the robot moves, and near its goal how
    far: the paper's direction, at the paper's speed or at half the distance per period."""
    target = np.array([7.0, -3.0])
    obs = Observation(neighbours=neighbours, target=target)
    paper = decide(obs, Params(d_u=4.0, mode=mode))
    settle = decide(obs, Params(d_u=4.0, mode=mode, arrival="settle"))
    if settle.any():
        assert abs(paper[0] * settle[1] - paper[1] * settle[0]) <= 1e-9 * (paper @ paper)
        assert paper @ settle > 0 and settle @ settle <= paper @ paper * (1 + 1e-12)
        return
    # held: for one of the two documented reasons, (a) arrived or (b) a step it would undo
    p = Params(d_u=4.0, mode=mode, arrival="settle")
    one = (neighbours[None], np.ones((1, len(neighbours)), bool), np.zeros((1, 0, 2)),
           np.zeros((1, 0), bool))
    goal = nominal_batch(*one, target[None], Params(d_u=4.0, mode=mode)).goal[0]
    if np.hypot(*goal) <= p.rest_tolerance * p.d_u:
        return
    step = nominal_batch(*one, target[None], p).velocity[0]
    assert step @ step > 0  # not arrived, so the step it holds is a real one
    moved = (neighbours[None] - step * p.period, *one[1:])
    ahead = nominal_batch(*moved, (target - step * p.period)[None], p).velocity[0]
    assert ahead @ step < -BACK * (step @ step)


def test_settle_keeps_the_obstacle_term_while_holding():
    params = Params(d_u=1.0, margin=2.0, arrival="settle")
    apex = np.array([0.0, math.sqrt(3) / 2])
    nb = np.array([[-0.5, 0.0], [0.5, 0.0]]) - apex
    held = decide(Observation(neighbours=nb, obstacles=np.array([[1.0, 0.0]])), params)
    np.testing.assert_allclose(held, [-0.5, 0.0])


@pytest.mark.parametrize(("field", "value"), [("radius", -0.1), ("safety", "cbf"),
                                              ("arrival", "park"), ("safety_gain", 0.0),
                                              ("rest_tolerance", -1.0)])
def test_params_reject_bad_safety_and_arrival_values(field, value):
    with pytest.raises(ValueError, match=field):
        Params(**{"d_u": 1.0, field: value})


def test_settle_judges_the_certified_step():
    """With safety on, the look-ahead moves the robot by its certified velocity: a robot held
    back by a body ahead is judged on the step it really takes (decide equals decide_batch)."""
    params = Params(d_u=4.0, mode="flock", v_max=2.0, period=0.05, radius=0.4,
                    safety="barrier", safety_margin=0.1, arrival="settle")
    nb = np.array([[0.95, 0.0], [4.0, 3.0], [-3.0, 2.0]])
    obs = Observation(neighbours=nb, target=np.array([30.0, 0.0]))
    one = decide(obs, params)
    batch = decide_batch(nb[None], np.ones((1, 3), bool), np.zeros((1, 0, 2)),
                         np.zeros((1, 0), bool), np.array([[30.0, 0.0]]), params)
    np.testing.assert_array_equal(one, batch.velocity[0])
    assert np.hypot(*one) <= 2.0 + 1e-12
    q = nb[0]
    assert q @ one <= params.safety_gain * (q @ q - 0.9**2) / 4 + 1e-9  # robot 0's constraint
