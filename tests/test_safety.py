"""agents.safety: the barrier QP is the exact projection, and a synchronous step keeps D."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from agents.controller import Observation, Params, decide, decide_batch, nominal_batch
from agents.safety import (
    barrier_velocity,
    constraints,
    neighbour_range,
    obstacle_range,
    project,
    safe_distance,
)

coord = st.floats(-3.0, 3.0, allow_nan=False)
vel = arrays(np.float64, (2,), elements=st.floats(-2.0, 2.0, allow_nan=False))


@given(u0=vel, a=arrays(np.float64, st.tuples(st.integers(1, 5), st.just(2)), elements=coord),
       b=arrays(np.float64, (5,), elements=st.floats(0.0, 2.0, allow_nan=False)),
       probe=arrays(np.float64, (64, 2), elements=st.floats(-4.0, 4.0, allow_nan=False)))
@settings(max_examples=300, deadline=None)
def test_project_is_the_projection_onto_the_feasible_polygon(u0, a, b, probe) -> None:
    """With b >= 0 the set holds 0: the answer is feasible, and no feasible point is closer
    (the obtuse-angle test of a projection onto a convex set, on probes and on 0)."""
    c = len(a)
    u = project(u0[None], a[None], b[None, :c], np.ones((1, c), bool))[0]
    scale = 1.0 + np.abs(b).max()
    assert np.all(a @ u <= b[:c] + 1e-8 * scale)
    feasible = probe[np.all(probe @ a.T <= b[:c], axis=1)]
    feasible = np.vstack([feasible, np.zeros((1, 2))])
    assert np.all((feasible - u) @ (u0 - u) <= 1e-7 * (1.0 + np.abs(u0).sum()))


def test_project_keeps_a_feasible_nominal_and_masks_padding() -> None:
    u0 = np.array([[0.3, -0.2]])
    a = np.array([[[1.0, 0.0], [0.0, 1.0]]])
    b = np.array([[1.0, -5.0]])
    out = project(u0, a, b, np.array([[True, False]]))
    np.testing.assert_array_equal(out, u0)


def test_infeasible_constraints_take_the_least_worst_violation() -> None:
    """u_x <= -1 and u_x >= 1 cannot both hold: the candidate with the smallest worst
    violation is u_x = 0 (both violated by 1)."""
    out = project(np.array([[0.5, 0.25]]), np.array([[[1.0, 0.0], [-1.0, 0.0]]]),
                  np.array([[-1.0, -1.0]]), np.ones((1, 2), bool))
    assert out[0, 0] == pytest.approx(0.0, abs=1e-12)


def _sense(pos: np.ndarray, i: int) -> tuple[np.ndarray, np.ndarray]:
    rel = np.delete(pos, i, axis=0) - pos[i]
    return rel, np.ones(len(rel), bool)


@given(seed=st.integers(0, 10_000), n=st.integers(2, 7), radius=st.floats(0.05, 0.5),
       margin=st.floats(0.0, 0.3), gamma_p=st.floats(0.05, 1.0))
@settings(max_examples=150, deadline=None)
def test_a_synchronous_step_keeps_every_pair_and_obstacle_at_d(seed, n, radius, margin,
                                                                gamma_p) -> None:
    """Robots at >= D, any nominal velocities, gamma·P <= 1: after p += u·P every pair is
    still >= D apart and every robot >= D_o from a convex (disc) obstacle."""
    rng = np.random.default_rng(seed)
    d = safe_distance(radius, margin)
    d_o = radius + margin
    disc = np.array([0.0, 0.0, 1.0])
    pos = []
    while len(pos) < n:
        p = rng.uniform(-3.0, 3.0, 2)
        if np.hypot(*p) - disc[2] >= d_o and all(np.hypot(*(p - q)) >= d for q in pos):
            pos.append(p)
    pos = np.array(pos)
    period, v_max = 0.1, 2.0
    gain = gamma_p / period
    nominal = rng.uniform(-v_max, v_max, (n, 2))
    out = np.zeros_like(nominal)
    for i in range(n):
        rel, ok = _sense(pos, i)
        dist = np.hypot(*pos[i])
        nearest = pos[i] / dist * disc[2] - pos[i]
        out[i] = barrier_velocity(nominal[i:i + 1], rel[None], ok[None], nearest[None, None],
                                  np.ones((1, 1), bool), radius, margin, gain, v_max)[0]
    assert np.all(np.hypot(*out.T) <= v_max * (1 + 1e-12))
    after = pos + out * period
    gaps = np.hypot(*(after[:, None] - after[None]).T)[~np.eye(n, dtype=bool)]
    assert gaps.min() >= d * (1 - 1e-9)
    assert (np.hypot(*after.T) - disc[2]).min() >= d_o * (1 - 1e-9) - 1e-12


@given(seed=st.integers(0, 10_000), angle=st.floats(-3.2, 3.2))
@settings(max_examples=80, deadline=None)
def test_barrier_is_rotation_equivariant(seed, angle) -> None:
    rng = np.random.default_rng(seed)
    rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    nb = rng.uniform(-1.5, 1.5, (1, 4, 2))
    ob = rng.uniform(-1.5, 1.5, (1, 1, 2))
    u0 = rng.uniform(-1.0, 1.0, (1, 2))
    ok, ook = np.ones((1, 4), bool), np.ones((1, 1), bool)
    base = barrier_velocity(u0, nb, ok, ob, ook, 0.2, 0.05, 5.0, 1.0)
    turned = barrier_velocity(u0 @ rot.T, nb @ rot.T, ok, ob @ rot.T, ook, 0.2, 0.05, 5.0, 1.0)
    np.testing.assert_allclose(turned, base @ rot.T, atol=1e-9)


def test_robots_beyond_the_ranges_never_change_the_command() -> None:
    radius, margin, gain, v_max = 0.3, 0.1, 4.0, 1.5
    far_nb = neighbour_range(radius, margin, gain, v_max) * 1.0001
    far_ob = obstacle_range(radius, margin, gain, v_max) * 1.0001
    u0 = np.array([[1.5, 0.0]])
    nb = np.array([[[far_nb, 0.0]]])
    ob = np.array([[[far_ob, 0.0]]])
    out = barrier_velocity(u0, nb, np.ones((1, 1), bool), ob, np.ones((1, 1), bool), radius,
                           margin, gain, v_max)
    np.testing.assert_array_equal(out, u0)
    a, _, valid = constraints(nb, np.ones((1, 1), bool), ob, np.ones((1, 1), bool), radius,
                              margin, gain, v_max)
    assert a.shape[1] == 0 and valid.shape == (1, 0)
    # Just inside the range the constraint binds for a robot driving straight at it.
    near = np.array([[[far_nb * 0.99, 0.0]]])
    inside = barrier_velocity(u0, near, np.ones((1, 1), bool), np.zeros((1, 0, 2)),
                              np.zeros((1, 0), bool), radius, margin, gain, v_max)
    assert inside[0, 0] < u0[0, 0]


def test_safety_off_is_the_paper_law_bit_for_bit() -> None:
    rng = np.random.default_rng(4)
    nb = rng.uniform(-6, 6, (5, 6, 2))
    ok = np.ones((5, 6), bool)
    ob = rng.uniform(-4, 4, (5, 2, 2))
    tg = rng.uniform(-20, 20, (5, 2))
    params = Params(d_u=2.0, mode="flock", margin=2.0, radius=0.3)
    a = decide_batch(nb, ok, ob, np.ones((5, 2), bool), tg, params)
    b = nominal_batch(nb, ok, ob, np.ones((5, 2), bool), tg, params)
    assert a.velocity.tobytes() == b.velocity.tobytes()


def test_decide_runs_the_barrier_two_robots_head_on_stop_at_d() -> None:
    """Two robots driving at each other, each running decide with its own half: they close
    in geometrically and never pass D."""
    params = Params(d_u=4.0, v_max=1.0, period=0.1, radius=0.4, safety="barrier",
                    safety_gain=10.0, safety_margin=0.1)
    d = safe_distance(0.4, 0.1)
    pos = np.array([[0.0, 0.0], [3.0, 0.0]])
    targets = np.array([[3.0, 0.0], [0.0, 0.0]])
    least = np.inf
    for _ in range(200):
        vel = []
        for i in range(2):
            other = pos[1 - i] - pos[i]
            # Aggregation with one neighbour holds, so drive them with flocking to the other's
            # start: nobody ahead but the other robot, which is the one s2 (virtual s1).
            obs = Observation(neighbours=other[None], target=targets[i] - pos[i])
            vel.append(decide(obs, Params(**{**params.__dict__, "mode": "flock"})))
        pos = pos + np.array(vel) * params.period
        least = min(least, float(np.hypot(*(pos[0] - pos[1]))))
    assert least >= d * (1 - 1e-9)
    assert least < d * 1.05  # they did close in: the filter held them, not the law
