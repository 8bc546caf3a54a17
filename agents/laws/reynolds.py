"""Reynolds' boids: separation, alignment and cohesion, plus seeking the target, as a velocity.

C. W. Reynolds, "Flocks, herds, and schools: a distributed behavioral model", SIGGRAPH 1987
(the three rules), and "Steering behaviors for autonomous characters", GDC 1999 (seek with
arrival, obstacle avoidance, and the steering = desired velocity − velocity form).

Rules:
1. Pure, broadcasting numpy: no clock, no RNG, no I/O. Same interface as the TFA law
   (``agents.laws.LawFn``); vectors in the robot's compass frame (robot at the origin).
2. Like TFA's ``decide_batch``, the command then passes the law's safety step
   (``agents.controller.safe_velocity``: unchanged with ``control.safety = "off"``, the
   paper; a barrier certificate on the sensed positions otherwise), so ``control.safety``
   means the same for every law.
3. It needs the robot's own velocity and the neighbours' relative velocities (alignment), from
   sensing (``velocity``, ``neighbour_velocities``); missing ones are read as zero.

The law, for robot i with velocity v (all sums over sensed robots j, r_j its relative position):

* Velocity behaviours give a desired velocity; their steering is (desired − v), truncated to
  the largest acceleration a_max (Reynolds 1999: steering = truncate(desired − velocity,
  max_force)). Position behaviours (separation, cohesion) give a steering force directly, so
  they turn a boid without dragging its speed toward zero.
* separation: robots within r_sep; force a_max·clip(Σ (r_sep/‖r_j‖ − 1)·(−r_j/‖r_j‖), 1),
  growing without bound as a robot comes close (1/r, as in Reynolds 1999);
* alignment: robots within r_nb; desired = their mean velocity v + mean(p_j − p_i);
* cohesion: robots within r_nb; force a_max·(mean r_j)/r_nb (toward their centre);
* seek with arrival (flocking with a target t): desired = v_max·min(1, ‖t‖/r_slow)·unit(t);
* obstacle avoidance (Reynolds 1999: steer sideways, away from the obstacle's lateral
  offset): for the sensed obstacle points O within ``margin``, with h = unit(v) the heading,
  the push w = Σ −O/‖O‖² loses its component along h when the obstacle is ahead (O·h > 0),
  leaving the lateral steer; head-on (no lateral part) the boid turns left (h rotated +90°).
  Desired = v_max·unit(that). Obstacles beside or behind push straight away.
* a = Σ_b w_b·steer_b over the behaviours that have something to act on, truncated to a_max;
  the command is one Euler step of the point-mass boid from its own sensed velocity over the
  control period T: v_cmd = clip(v + T·a, v_max) (``agents.laws.integrator`` with no damping
  term: a is bounded by a_max, so the explicit step is stable). Pure: velocity in, command out.

Parameters (``ReynoldsGains``). The 1987 paper gives no numbers. Ours follow the classic
boids reference implementation of D. Shiffman, "The Nature of Code" (2012), ch. 6: weights
separation 1.5, alignment 1.0, cohesion 1.0; neighbour radius twice the separation radius;
here r_sep = d_u (the spacing the comparison asks for) and r_nb = 2·d_u. Seek 1.0, avoidance
3.0 (obstacles first, as Reynolds' prioritised allocation puts them), a_max = 2·v_max per
second and r_slow = d_u are ours.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from agents.controller import Decision, Params, clip_speed
from agents.laws.integrator import stepped_decision
from agents.vec import norm, unit

#: Points nearer than this (units) have no usable direction: they push nothing, so 1/d and
#: 1/d² stay finite (a coincident point is a sensing fault, not a neighbour to flee).
MIN_DISTANCE = 1e-9


@dataclass(frozen=True)
class ReynoldsGains:
    """The boids' constants (module docstring); None distances derive from d_u or v_max.

    Attributes:
        r_separation: Separation radius, units; None: d_u.
        r_neighbour: Alignment and cohesion radius, units; None: 2·d_u.
        w_separation, w_alignment, w_cohesion, w_seek, w_avoid: Behaviour weights.
        max_accel: Largest steering acceleration, units/s²; None: 2·v_max per second.
        slowing_radius: Arrival's slowing radius, units; None: d_u.
    """

    r_separation: float | None = None
    r_neighbour: float | None = None
    w_separation: float = 1.5
    w_alignment: float = 1.0
    w_cohesion: float = 1.0
    w_seek: float = 1.0
    w_avoid: float = 3.0
    max_accel: float | None = None
    slowing_radius: float | None = None


def _mean(values: NDArray[np.float64], mask: NDArray[np.bool_]) -> NDArray[np.float64]:
    count = mask.sum(axis=1)
    total = np.einsum("nk,nkd->nd", mask.astype(np.float64), values)
    out: NDArray[np.float64] = total / np.maximum(count, 1)[:, None]
    return out


def _push(points: NDArray[np.float64], mask: NDArray[np.bool_]) -> NDArray[np.float64]:
    """Σ −r/‖r‖² over the masked points (points within ``MIN_DISTANCE`` count for nothing)."""
    d2 = np.sum(points * points, axis=-1)
    use = mask & (d2 > MIN_DISTANCE * MIN_DISTANCE)
    out: NDArray[np.float64] = -np.einsum("nk,nkd->nd",
                                          np.where(use, 1.0 / np.where(use, d2, 1.0), 0.0),
                                          points)
    return out


def _avoid(points: NDArray[np.float64], mask: NDArray[np.bool_],
           velocity: NDArray[np.float64]) -> NDArray[np.float64]:
    """The unit avoidance direction (module docstring), shape ``(n, 2)``."""
    heading = unit(velocity)
    push = _push(points, mask)
    ahead = (mask & (np.einsum("nkd,nd->nk", points, heading) > 0)).any(axis=1)
    lateral = push - np.einsum("nd,nd->n", push, heading)[:, None] * heading
    left = np.stack([-heading[:, 1], heading[:, 0]], axis=1)
    side = np.where((norm(lateral) > 1e-9 * norm(push))[:, None], lateral, left)
    out: NDArray[np.float64] = unit(np.where(ahead[:, None], side, push))
    return out


def dynamics(neighbours: ArrayLike, neighbour_valid: ArrayLike, obstacles: ArrayLike,
             obstacle_valid: ArrayLike, target: ArrayLike | None, params: Params, *,
             velocity: ArrayLike | None = None, neighbour_velocities: ArrayLike | None = None,
             gains: object | None = None) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``acceleration`` as ``agents.laws.integrator``'s (f, M): (a, 0)."""
    a = acceleration(neighbours, neighbour_valid, obstacles, obstacle_valid, target, params,
                     velocity=velocity, neighbour_velocities=neighbour_velocities, gains=gains)
    return a, np.zeros((*a.shape, 2))


def acceleration(neighbours: ArrayLike, neighbour_valid: ArrayLike, obstacles: ArrayLike,
                 obstacle_valid: ArrayLike, target: ArrayLike | None, params: Params, *,
                 velocity: ArrayLike | None = None,
                 neighbour_velocities: ArrayLike | None = None,
                 gains: object | None = None) -> NDArray[np.float64]:
    """The boids' steering acceleration a (module docstring), shape ``(n, 2)``, units/s².

    Args:
        neighbours, neighbour_valid, obstacles, obstacle_valid, target, params: As
            ``agents.controller.decide_batch`` (``params.margin`` is the avoidance radius).
        velocity: Shape ``(n, 2)``, own velocities, units/s; None: zero.
        neighbour_velocities: Shape ``(n, K, 2)``, p_j − p_i, units/s; None: zero.
        gains: A ``ReynoldsGains``, or None for the defaults.
    """
    if gains is not None and not isinstance(gains, ReynoldsGains):
        raise TypeError(f"reynolds takes ReynoldsGains, got {type(gains).__name__}")
    g = gains or ReynoldsGains()
    q = np.asarray(neighbours, dtype=np.float64)
    n = q.shape[0]
    ok = np.asarray(neighbour_valid, dtype=bool).reshape(q.shape[:2])
    v = np.zeros((n, 2)) if velocity is None else np.asarray(velocity, np.float64).reshape(n, 2)
    p_rel = (np.zeros_like(q) if neighbour_velocities is None
             else np.broadcast_to(np.asarray(neighbour_velocities, np.float64), q.shape))
    vmax = params.v_max
    r_sep = g.r_separation if g.r_separation is not None else params.d_u
    r_nb = g.r_neighbour if g.r_neighbour is not None else 2.0 * params.d_u
    a_max = g.max_accel if g.max_accel is not None else 2.0 * vmax
    r_slow = g.slowing_radius if g.slowing_radius is not None else params.d_u
    dist = norm(q)

    def steer(desired: NDArray[np.float64], active: NDArray[np.bool_]) -> NDArray[np.float64]:
        out: NDArray[np.float64] = np.where(active[:, None],
                                            clip_speed(desired - v, a_max), 0.0)
        return out

    sep = ok & (dist < r_sep)
    nb = ok & (dist < r_nb)
    has_nb = np.asarray(nb.any(axis=1), dtype=np.bool_)
    near = sep & (dist > MIN_DISTANCE)
    safe = np.where(near, dist, 1.0)
    crowd = np.where(near, r_sep / safe - 1.0, 0.0)
    away = -np.einsum("nk,nkd->nd", crowd / safe, q)
    acc: NDArray[np.float64] = g.w_separation * a_max * clip_speed(away, 1.0)
    acc = acc + g.w_alignment * steer(v + _mean(p_rel, nb), has_nb)
    acc = acc + g.w_cohesion * a_max * _mean(q, nb) / r_nb
    if params.mode == "flock" and target is not None:
        tgt = np.asarray(target, dtype=np.float64).reshape(n, 2)
        speed = vmax * np.minimum(1.0, norm(tgt) / r_slow)
        acc = acc + g.w_seek * steer(unit(tgt) * speed[:, None], np.ones(n, dtype=np.bool_))
    ob = np.asarray(obstacles, dtype=np.float64).reshape(n, -1, 2)
    if ob.shape[1]:
        close = np.asarray(obstacle_valid, dtype=bool).reshape(n, -1) & (norm(ob) < params.margin)
        near = np.asarray(close.any(axis=1), dtype=np.bool_)
        acc = acc + g.w_avoid * steer(vmax * _avoid(ob, close, v), near)
    out: NDArray[np.float64] = clip_speed(acc, a_max)
    return out


def decide_batch(neighbours: ArrayLike, neighbour_valid: ArrayLike, obstacles: ArrayLike,
                 obstacle_valid: ArrayLike, target: ArrayLike | None, params: Params, *,
                 velocity: ArrayLike | None = None,
                 neighbour_velocities: ArrayLike | None = None,
                 gains: object | None = None) -> Decision:
    """The boids law for n robots: v_cmd = clip(v + T·a, v_max) (module docstring).

    Args:
        neighbours, neighbour_valid, obstacles, obstacle_valid, target, params, velocity,
            neighbour_velocities, gains: As ``acceleration``.

    Returns:
        The ``Decision``: ``goal`` is v_cmd·T; ``i1``/``i2`` are -1 (no pair is selected).
    """
    n = np.asarray(neighbours).shape[0]
    v = np.zeros((n, 2)) if velocity is None else np.asarray(velocity, np.float64).reshape(n, 2)
    acc = acceleration(neighbours, neighbour_valid, obstacles, obstacle_valid, target, params,
                       velocity=v, neighbour_velocities=neighbour_velocities, gains=gains)
    return stepped_decision(v, acc, neighbours, neighbour_valid, obstacles, obstacle_valid, params)
