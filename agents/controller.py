"""The whole TFA decision of a robot: sensed points in, velocity out.

Rules:
1. Pure numpy: no clock, no RNG, no I/O. ``decide_batch`` is the law; ``decide`` is the same law
   for one robot (a batch of one), so the agent process and the batch simulator run one code.
2. Frames: everything is in the robot's compass frame (robot at origin, x east, y north).

The law, per robot (paper sections III–V):
* Aggregation (``mode="aggregate"``): select (s1, s2) among all sensed robots and head for
  p_g = goal_position(s1, s2). A robot that senses fewer than two robots holds still: TFA has no
  goal without two neighbours, and the paper assumes every robot has two (section IV).
* Flocking (``mode="flock"``): SA_d is the open half of the sensing disc toward the target
  (points with p·u > 0, u the unit vector to the target).
  - ≥ 2 robots in SA_d: select (s1, s2) among them, as in aggregation;
  - exactly 1: s1 is a virtual point at ``virtual_distance`` along u and s2 is that robot;
    the paper says only "an adequate distance". Our default is 1.9·d_u. At d_u a front robot
    whose lone neighbour ahead is d_u away is already at its goal (it lies d_u from both), so
    the front of the swarm can freeze: fig9a/fig9b froze in 2 of 30 seeds each. Below 2·d_u
    the triangle stays regular (the pseudo-code takes the centroid when |p_i s1| > 2·d_u, and
    exactly 2·d_u would flip on rounding). Set ``virtual_distance = d_u`` for the other reading;
  - none: head for the target itself.
  A flocking robot whose reply carries no target falls back to aggregation.
* Speed. ``constant``: the paper's unit speed (``v_max``) toward p_g, which gives Fig. 3's
  oscillation; ``proportional``: min(v_max, gain·|p_g|). Both are capped at |p_g|/period so a
  command held for one control period never overshoots p_g (half that with ``settle``).
* Obstacles: v = v_tfa + v_max · repulsion (Eq. 1–2), then clipped to v_max.
* Arrival (``arrival``; the paper is silent on coming to rest). ``"paper"``: as above, so a
  robot whose pair flips between two near-tied neighbours (or whose SA_d flips next to the
  target, or two robots each flip the other's) steps and steps back the next period, a
  two-tick back-and-forth at up to full speed that never ends. ``"settle"`` holds a robot
  still (goal 0; the obstacle term stays) when (a) its p_g lies within ``rest_tolerance``·d_u
  of it: it has arrived (on the target, or its triangle within that tolerance of E_i); or
  (b) one period's step would be undone: the whole law (with safety) evaluated from where
  the step would take it, on the same sensed positions, points back (``decide_batch``). A
  robot moves again as soon as a neighbour's motion makes its step stick. Memoryless: it
  reads only what it senses now. The cost: a robot may rest up to one step (v_max·period) or
  the tolerance off its goal, and the look-ahead assumes the others hold still. The default
  tolerance, 0.04, is inside the ±5% band the formation is measured with. (c) Near its goal a
  settling robot steps at most half-way there in one period (``SETTLE_STEP``, speed cap
  |p_g|/(2·period) instead of |p_g|/period). Every robot stepping fully onto a goal that its
  neighbours' steps move again is a Jacobi iteration with factor 1: the lattice "breathes",
  and pairs of robots flip each other's pair in cycles no look-ahead with the others still can
  see; half steps damp it.
* Safety (``safety``): ``"off"`` is the paper (points, no robot-robot avoidance);
  ``"barrier"`` passes the velocity through ``agents.safety.barrier_velocity``, which keeps
  bodies of ``radius`` apart using the sensed positions only (see ``agents.safety``).
  ``nominal_batch`` is the law before safety; ``decide_batch`` is the whole law.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from agents.motion import SETTLE_STEP, clip_speed, cruise_speed, goal_speed_cap, obstacle_velocity
from agents.neighbours import select_pairs
from agents.params import (
    ARRIVALS,
    MODES,
    SPEED_MODELS,
    VIRTUAL_FACTOR,
    Arrival,
    Mode,
    Params,
    SpeedModel,
)
from agents.safety import barrier_velocity, neighbour_range
from agents.tfa import goal_position
from agents.vec import norm, unit

__all__ = ["ARRIVALS", "MODES", "SETTLE_STEP", "SPEED_MODELS", "VIRTUAL_FACTOR", "Arrival",
           "Decision", "Mode", "Observation", "Params", "SpeedModel", "clip_speed", "cruise_speed",
           "decide", "decide_batch", "flock_direction", "goal_speed_cap", "half_disc",
           "needs_all_neighbours", "nominal_batch", "obstacle_velocity", "safe_velocity",
           "safety_range"]
#: ``settle`` holds a robot whose look-ahead velocity points back more than this fraction of
#: its velocity (v'·v < −BACK·|v|²): a step it would undo.
BACK = 0.5


@dataclass(frozen=True)
class Observation:
    """What one robot senses, in its compass frame.

    Attributes:
        neighbours: Shape ``(k, 2)``, sensed robots, units.
        obstacles: Shape ``(m, 2)``, nearest point of each sensed obstacle, units.
        target: Shape ``(2,)`` relative target position, or None.
        velocity: Shape ``(2,)``, the robot's own measured velocity, units/s, or None (the
            world does not measure it). TFA ignores it; see ``agents.laws``.
        neighbour_velocities: Shape ``(k, 2)``, each sensed robot's velocity relative to the
            robot, rows as ``neighbours``, units/s, or None.
    """

    neighbours: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 2)))
    obstacles: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 2)))
    target: NDArray[np.float64] | None = None
    velocity: NDArray[np.float64] | None = None
    neighbour_velocities: NDArray[np.float64] | None = None


@dataclass(frozen=True)
class Decision:
    """The law's output for a batch of robots.

    Attributes:
        velocity: Shape ``(n, 2)``, commanded velocity, units/s.
        goal: Shape ``(n, 2)``, p_g (the target when heading for it; 0 when holding).
        i1: Shape ``(n,)``, index of s1 among the candidates; -1 when s1 is virtual or absent.
        i2: Shape ``(n,)``, index of s2 among the candidates; -1 when absent.
    """

    velocity: NDArray[np.float64]
    goal: NDArray[np.float64]
    i1: NDArray[np.intp]
    i2: NDArray[np.intp]


def flock_direction(target: ArrayLike) -> NDArray[np.float64]:
    """The unit flocking vector u toward the target; (0, 0) when the robot is on it.

    Args:
        target: Shape ``(..., 2)``, the target relative to each robot, units.

    Returns:
        Shape ``(..., 2)``, unitless.
    """
    return unit(target)


def half_disc(points: ArrayLike, valid: ArrayLike, direction: ArrayLike) -> NDArray[np.bool_]:
    """Which candidates lie in SA_d, the open half of the sensing disc along ``direction``.

    Args:
        points: Shape ``(n, K, 2)``, candidates in each robot's frame, units.
        valid: Shape ``(n, K)``, bool, the candidates sensed (within SR, not padding).
        direction: Shape ``(n, 2)``, each robot's ``flock_direction``.

    Returns:
        Shape ``(n, K)``, bool: ``valid`` and p·u > 0.
    """
    pts = np.asarray(points, dtype=np.float64)
    u = np.asarray(direction, dtype=np.float64)
    ahead: NDArray[np.bool_] = np.asarray(valid, dtype=bool) & (
        np.einsum("nkd,nd->nk", pts, u) > 0.0)
    return ahead


def _take(points: NDArray[np.float64], index: NDArray[np.intp]) -> NDArray[np.float64]:
    return np.take_along_axis(points, np.maximum(index, 0)[:, None, None], axis=1)[:, 0, :]


def needs_all_neighbours(params: Params) -> bool:
    """Whether ``decide_batch`` needs every sensed robot, not the pair and the nearby ones.

    With ``arrival = "paper"`` it is ``nominal_batch`` (which reads only the selected pair, so
    the batch simulator may hand it just that pair, ``world.neighbour_search``) then
    ``safe_velocity`` (the robots within ``safety_range``); ``settle``'s look-ahead selects
    again from a shifted position, among everyone sensed.
    """
    return params.arrival == "settle"


def nominal_batch(neighbours: ArrayLike, neighbour_valid: ArrayLike, obstacles: ArrayLike,
                  obstacle_valid: ArrayLike, target: ArrayLike | None,
                  params: Params) -> Decision:
    """The law before safety (TFA, arrival's deadband, obstacle term, speed clip), n robots.

    It depends on the neighbours only through the selected pair. ``settle``'s look-ahead is
    not here: it judges the certified velocity, so it is part of ``decide_batch``.

    Args:
        neighbours, neighbour_valid, obstacles, obstacle_valid, target, params: As
            ``decide_batch``.

    Returns:
        The ``Decision`` for every robot.
    """
    return _nominal(neighbours, neighbour_valid, obstacles, obstacle_valid, target, params)


def _nominal(neighbours: ArrayLike, neighbour_valid: ArrayLike, obstacles: ArrayLike,
             obstacle_valid: ArrayLike, target: ArrayLike | None, params: Params,
             hold: NDArray[np.bool_] | None = None) -> Decision:
    """``nominal_batch``; robots ``hold`` (shape ``(n,)``) get goal 0 (``settle``)."""
    pts = np.asarray(neighbours, dtype=np.float64)
    ok = np.asarray(neighbour_valid, dtype=bool)
    n = pts.shape[0]
    if pts.shape[1] == 0:  # nobody sensed: one padding column keeps the gathers in bounds
        pts, ok = np.zeros((n, 1, 2)), np.zeros((n, 1), dtype=bool)
    flock = params.mode == "flock" and target is not None
    if flock:
        tgt = np.asarray(target, dtype=np.float64).reshape(n, 2)
        u = flock_direction(tgt)
        ahead = half_disc(pts, ok, u)
    else:
        ahead = ok
    count = ahead.sum(axis=1)
    i1, i2 = select_pairs(pts, ahead)
    s1 = _take(pts, i1)
    s2 = _take(pts, i2)
    if flock:
        one = count == 1
        # Exactly one ahead: s1 is the virtual point, s2 the lone robot (found as i1 above).
        s2 = np.where(one[:, None], s1, s2)
        s1 = np.where(one[:, None], params.flock_distance * u, s1)
        i2 = np.where(one, i1, i2)
        i1 = np.where(one, -1, i1)
        has_pair = count >= 1
    else:
        has_pair = count >= 2
    goal = goal_position(s1, s2, params.d_u, params.irregular_rule)
    if flock:
        goal = np.where(has_pair[:, None], goal, tgt)
    else:
        goal = np.where(has_pair[:, None], goal, 0.0)
    i1 = np.where(count >= (1 if flock else 2), i1, -1)
    i2 = np.where(has_pair, i2, -1)
    if params.arrival == "settle":
        rest = norm(goal) <= params.rest_tolerance * params.d_u
        goal = np.where((rest if hold is None else rest | hold)[:, None], 0.0, goal)

    gdist = norm(goal)
    speed = np.minimum(cruise_speed(gdist, params), goal_speed_cap(gdist, params))
    vel = unit(goal) * speed[:, None]
    obs = np.asarray(obstacles, dtype=np.float64)
    if obs.size:  # without obstacles nothing is added, so no -0.0 turns into 0.0
        vel = vel + obstacle_velocity(obs, obstacle_valid, params)
    vel = clip_speed(vel, params.v_max)
    return Decision(velocity=vel, goal=goal, i1=i1.astype(np.intp), i2=i2.astype(np.intp))


def safe_velocity(nominal: ArrayLike, neighbours: ArrayLike, neighbour_valid: ArrayLike,
                  obstacles: ArrayLike, obstacle_valid: ArrayLike,
                  params: Params) -> NDArray[np.float64]:
    """The law's safety step: ``nominal`` unchanged when ``safety = "off"``, else certified.

    Args:
        nominal: Shape ``(n, 2)``, velocity from ``nominal_batch``, units/s.
        neighbours: Shape ``(n, K, 2)``, sensed robots, robot frame (all within SR, or at
            least those within ``safety_range(params)``), units.
        neighbour_valid: Shape ``(n, K)``, bool.
        obstacles: Shape ``(n, M, 2)``, nearest obstacle points, units.
        obstacle_valid: Shape ``(n, M)``, bool.
        params: Gives radius, safety, safety_gain, safety_margin and v_max.

    Returns:
        Shape ``(n, 2)``, units/s.
    """
    vel = np.asarray(nominal, dtype=np.float64)
    if params.safety == "off":
        return vel
    return barrier_velocity(vel, neighbours, neighbour_valid, obstacles, obstacle_valid,
                            params.radius, params.safety_margin, params.safety_gain,
                            params.v_max)


def safety_range(params: Params) -> float:
    """Robots farther than this (units) never change ``safe_velocity``; 0 when safety is off."""
    if params.safety == "off":
        return 0.0
    return neighbour_range(params.radius, params.safety_margin, params.safety_gain,
                           params.v_max)


def decide_batch(neighbours: ArrayLike, neighbour_valid: ArrayLike, obstacles: ArrayLike,
                 obstacle_valid: ArrayLike, target: ArrayLike | None,
                 params: Params) -> Decision:
    """Runs the whole law for n robots at once: ``nominal_batch``, ``safe_velocity``, and,
    with ``arrival = "settle"``, the look-ahead that holds a step the law would undo
    (``_undone``; a held robot's goal is 0, and its velocity is certified again).

    Args:
        neighbours: Shape ``(n, K, 2)``, padded sensed robots per robot, each in its own frame.
        neighbour_valid: Shape ``(n, K)``, bool, False for padding.
        obstacles: Shape ``(n, M, 2)``, padded nearest obstacle points.
        obstacle_valid: Shape ``(n, M)``, bool.
        target: Shape ``(n, 2)`` relative target per robot, or None (no target).
        params: Shared control parameters.

    Returns:
        The ``Decision`` for every robot (``goal`` is the TFA/arrival goal before safety).
    """
    dec = nominal_batch(neighbours, neighbour_valid, obstacles, obstacle_valid, target, params)
    if params.safety == "off" and params.arrival != "settle":
        return dec
    vel = safe_velocity(dec.velocity, neighbours, neighbour_valid, obstacles, obstacle_valid,
                        params)
    if params.arrival == "settle":
        back = _undone(vel, neighbours, neighbour_valid, obstacles, obstacle_valid, target,
                       params)
        if back.any():
            dec = _nominal(neighbours, neighbour_valid, obstacles, obstacle_valid, target,
                           params, back)
            vel = safe_velocity(dec.velocity, neighbours, neighbour_valid, obstacles,
                                obstacle_valid, params)
    return Decision(velocity=vel, goal=dec.goal, i1=dec.i1, i2=dec.i2)


def _undone(velocity: NDArray[np.float64], neighbours: ArrayLike, neighbour_valid: ArrayLike,
            obstacles: ArrayLike, obstacle_valid: ArrayLike, target: ArrayLike | None,
            params: Params) -> NDArray[np.bool_]:
    """``settle``'s look-ahead: which robots' step of velocity·period the law would undo.

    The whole law (nominal, then safety) is evaluated from where the step would take each
    robot: every sensed point and the target shifted by minus the step, the same robots
    sensed, the others assumed still. A step is undone when the look-ahead velocity v' points
    back: v'·v < −``BACK``·|v|².

    Returns:
        Shape ``(n,)``, bool.
    """
    step = velocity * params.period
    pts = np.asarray(neighbours, dtype=np.float64) - step[:, None, :]
    obs = np.asarray(obstacles, dtype=np.float64)
    obs = obs - step[:, None, :] if obs.size else obs
    moved = None if target is None else np.asarray(target, dtype=np.float64) - step
    then = _nominal(pts, neighbour_valid, obs, obstacle_valid, moved, params)
    then_vel = safe_velocity(then.velocity, pts, neighbour_valid, obs, obstacle_valid, params)
    back: NDArray[np.bool_] = (then_vel * velocity).sum(axis=-1) < -BACK * (
        velocity * velocity).sum(axis=-1)
    return back


def decide(observation: Observation, params: Params) -> NDArray[np.float64]:
    """Runs the TFA law for one robot: the same code as ``decide_batch``, for a batch of one.

    Args:
        observation: What the robot senses, in its compass frame.
        params: Its control parameters.

    Returns:
        Shape ``(2,)``: the velocity command, units/s, compass frame.

    Examples:
        >>> obs = Observation(neighbours=np.array([[10.0, 0.0], [5.0, 8.660254]]))
        >>> np.round(decide(obs, Params(d_u=10.0)), 6) + 0.0  # already at E_i: hold
        array([0., 0.])
    """
    nb = np.asarray(observation.neighbours, dtype=np.float64).reshape(1, -1, 2)
    ob = np.asarray(observation.obstacles, dtype=np.float64).reshape(1, -1, 2)
    tgt = None if observation.target is None else np.asarray(observation.target).reshape(1, 2)
    out = decide_batch(nb, np.ones(nb.shape[:2], bool), ob, np.ones(ob.shape[:2], bool), tgt,
                       params)
    velocity: NDArray[np.float64] = out.velocity[0]
    return velocity
