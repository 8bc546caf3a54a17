"""Robot-robot and robot-obstacle safety: barrier certificates for single integrators.

Rules:
1. Pure, broadcasting numpy: no clock, no RNG, no I/O. It uses only what a robot senses: the
   relative positions of the robots and of the nearest obstacle points in its compass frame.
   No communication, no identities, no velocities of others.
2. It filters a velocity the rest of the law has already chosen (``agents.controller``): the
   TFA, arrival and obstacle terms decide where to go; this module only keeps bodies apart.

The method (``safety = "barrier"``) is the decentralised safety barrier certificate of Wang,
Ames and Egerstedt, "Safety barrier certificates for collisions-free multirobot systems", IEEE
T-RO 33(3), 2017, for single integrators (ṗ = u), with the pairwise constraint split evenly
between the two robots of each pair (their Eq. 13, as in the Robotarium's
``create_single_integrator_barrier_certificate``):

* A sensed robot at q (robot frame): h = |q|² − D², D = 2·radius + safety_margin. The pair stays
  safe if ḣ = −2 q·(u_i − u_j) ≥ −γ h. Robot i takes half: **q·u ≤ γ h / 4** (robot j, which
  senses −q, takes the other half).
* A sensed obstacle point o (the nearest point of a convex obstacle): h = |o|² − D_o²,
  D_o = radius + safety_margin, with ∇h = −2o; the obstacle does not move, so robot i takes the
  whole: **o·u ≤ γ h / 2**.
* The command is the closest velocity to the nominal one that meets every constraint (a QP,
  min |u − û|²). In 2-D its optimum has at most two active constraints, so it is found
  exactly in closed form: the feasible point nearest û among û itself, its projections on
  each constraint line and the intersections of each pair of lines. Then |u| is capped at
  v_max by scaling, which keeps every constraint with h ≥ 0 (u = 0 meets them all).
* Only constraints that can bind at some |u| ≤ v_max are kept: robots closer than
  ``neighbour_range`` and obstacle points closer than ``obstacle_range``. Dropping the others
  does not change the optimum while h ≥ 0 (the projection onto a convex set holding 0 is no
  longer than û, so it lies in the v_max disc, where they hold). The batch simulator senses
  exactly these ranges.
* Infeasible constraints (possible only once a pair is already inside D, h < 0, with robots on
  several sides): the candidate (or u = 0) with the smallest worst violation, a written choice.

Guarantees, and what is not guaranteed:
* Synchronous updates, exact sensing, zero-order hold for a period P with γ·P ≤ 1: because
  |q|² is convex, h(t + P) ≥ h + P·ḣ(t) ≥ (1 − γP)·h ≥ 0, for a pair and for a convex
  obstacle. So no two bodies come closer than D and none closer than D_o to an obstacle, once
  they start outside (the start placement of ``world.batch`` ensures it).
* Asynchrony and sensing delay: the split assumes both robots act on the same positions. A
  robot acting on positions τ old may find the pair up to 2·v_max·τ closer than it sensed,
  and a robot that keeps an old command has not seen the new constraint. No invariance is
  claimed then; ``safety_margin`` ≥ 2·v_max·τ_max (τ_max the oldest position a command is
  based on, plus a command's hold time beyond P) is the sizing rule that keeps 2·radius in
  the measured runs, not a proof.
* A body that does not move (a dead robot that stays) is kept at D too: the live robot's half
  alone gives ḣ ≥ −γh/2.
* Not guaranteed: robots that move without the filter (another law, a stale or replayed
  command), sensing noise beyond the margin, robots never sensed (beyond SR or a dropped
  reading), and progress: the filter can hold robots still (deadlock) where the TFA goals
  push into each other; the nominal law is what moves them on.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

Safety = Literal["off", "barrier"]
SAFETY_METHODS: tuple[str, ...] = ("off", "barrier")
#: Relative slack of the feasibility test: far above rounding, far below any geometry.
FEASIBLE_EPS = 1e-9
#: Constraint normals shorter than this (units², a body 1e-9 units away) give no direction to
#: project along; they still count in the feasibility test.
TINY_NORMAL = 1e-18


def safe_distance(radius: float, margin: float) -> float:
    """D, the least distance kept between two robot centres: 2·radius + margin, units."""
    return 2.0 * float(radius) + float(margin)


def neighbour_range(radius: float, margin: float, gain: float, v_max: float) -> float:
    """Beyond this distance (units) no robot's constraint q·u ≤ γh/4 binds for |u| ≤ v_max.

    It solves |q|·v_max = γ(|q|² − D²)/4 for |q|.
    """
    d = safe_distance(radius, margin)
    return (2.0 * v_max + math.sqrt(4.0 * v_max**2 + gain**2 * d**2)) / gain


def obstacle_range(radius: float, margin: float, gain: float, v_max: float) -> float:
    """Beyond this distance (units) no obstacle constraint o·u ≤ γh/2 binds for |u| ≤ v_max."""
    d = float(radius) + float(margin)
    return (v_max + math.sqrt(v_max**2 + gain**2 * d**2)) / gain


def _compact(points: NDArray[np.float64], keep: NDArray[np.bool_]
             ) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Moves the kept rows of each robot to the front, in their order; width = most kept."""
    width = int(keep.sum(axis=-1).max(initial=0))
    order = np.argsort(~keep, axis=-1, kind="stable")[..., :width]
    pts = np.take_along_axis(points, order[..., None], axis=-2)
    ok = np.take_along_axis(keep, order, axis=-1)
    return pts, ok


def constraints(neighbours: ArrayLike, neighbour_valid: ArrayLike, obstacles: ArrayLike,
                obstacle_valid: ArrayLike, radius: float, margin: float, gain: float,
                v_max: float) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                       NDArray[np.bool_]]:
    """The half-planes a·u ≤ b of each robot (module docstring), robots first.

    Args:
        neighbours: Shape ``(n, K, 2)``, sensed robots, robot frame, units.
        neighbour_valid: Shape ``(n, K)``, bool.
        obstacles: Shape ``(n, M, 2)``, nearest obstacle points, robot frame, units.
        obstacle_valid: Shape ``(n, M)``, bool.
        radius: Body radius, units.
        margin: Extra distance kept, units.
        gain: γ, 1/s.
        v_max: Top speed, units/s.

    Returns:
        ``(a, b, valid)``: shapes ``(n, C, 2)`` (units), ``(n, C)`` (units²/s) and ``(n, C)``.
    """
    nb = np.asarray(neighbours, dtype=np.float64)
    ob = np.asarray(obstacles, dtype=np.float64)
    n = nb.shape[0]
    nb = nb.reshape(n, -1, 2)
    ob = ob.reshape(n, -1, 2)
    nb_ok = np.asarray(neighbour_valid, dtype=bool).reshape(n, -1)
    ob_ok = np.asarray(obstacle_valid, dtype=bool).reshape(n, -1)
    nb_sq = (nb * nb).sum(axis=-1)
    ob_sq = (ob * ob).sum(axis=-1)
    nb_ok = nb_ok & (nb_sq < neighbour_range(radius, margin, gain, v_max) ** 2)
    ob_ok = ob_ok & (ob_sq < obstacle_range(radius, margin, gain, v_max) ** 2)
    nb, nb_ok = _compact(nb, nb_ok)
    ob, ob_ok = _compact(ob, ob_ok)
    d = safe_distance(radius, margin)
    d_o = float(radius) + float(margin)
    b_nb = gain * ((nb * nb).sum(axis=-1) - d * d) / 4.0
    b_ob = gain * ((ob * ob).sum(axis=-1) - d_o * d_o) / 2.0
    a = np.concatenate([nb, ob], axis=1)
    b = np.concatenate([b_nb, b_ob], axis=1)
    valid = np.concatenate([nb_ok, ob_ok], axis=1)
    return a, np.where(valid, b, 0.0), valid


def project(nominal: ArrayLike, a: ArrayLike, b: ArrayLike,
            valid: ArrayLike) -> NDArray[np.float64]:
    """The QP min |u − û|² s.t. a_k·u ≤ b_k (valid k), solved exactly per robot.

    Args:
        nominal: Shape ``(n, 2)``, û, units/s.
        a: Shape ``(n, C, 2)``.
        b: Shape ``(n, C)``.
        valid: Shape ``(n, C)``, bool; invalid rows are no constraint.

    Returns:
        Shape ``(n, 2)``: the optimum; where no point meets every constraint, the candidate
        (or 0) with the smallest worst violation.

    Examples:
        >>> project([[1.0, 0.0]], [[[1.0, 0.0]]], [[0.25]], [[True]])  # u_x <= 0.25
        array([[0.25, 0.  ]])
    """
    u0 = np.asarray(nominal, dtype=np.float64)
    n = u0.shape[0]
    a = np.asarray(a, dtype=np.float64).reshape(n, -1, 2)
    b = np.asarray(b, dtype=np.float64).reshape(n, -1)
    ok = np.asarray(valid, dtype=bool).reshape(n, -1)
    c = a.shape[1]
    cands = [u0[:, None, :], np.zeros((n, 1, 2))]
    cand_ok = [np.ones((n, 1), bool), np.ones((n, 1), bool)]
    if c:
        aa = (a * a).sum(axis=-1)
        usable = aa > TINY_NORMAL
        safe_aa = np.where(usable, aa, 1.0)
        excess = (a * u0[:, None, :]).sum(axis=-1) - b
        cands.append(u0[:, None, :] - (excess / safe_aa)[..., None] * a)
        cand_ok.append(ok & usable)
        j, k = np.triu_indices(c, 1)
        if j.size:
            a1, a2, b1, b2 = a[:, j], a[:, k], b[:, j], b[:, k]
            det = a1[..., 0] * a2[..., 1] - a1[..., 1] * a2[..., 0]
            scale = np.sqrt(aa[:, j] * aa[:, k])
            regular = usable[:, j] & usable[:, k] & (np.abs(det) > 1e-12 * scale)
            sdet = np.where(regular, det, 1.0)
            x = (b1 * a2[..., 1] - b2 * a1[..., 1]) / sdet
            y = (a1[..., 0] * b2 - a2[..., 0] * b1) / sdet
            cands.append(np.stack([x, y], axis=-1))
            cand_ok.append(ok[:, j] & ok[:, k] & regular)
    pts = np.concatenate(cands, axis=1)                     # (n, P, 2)
    usable = np.concatenate(cand_ok, axis=1)                # (n, P)
    pts = np.where(usable[..., None], pts, 0.0)
    viol = np.einsum("npd,ncd->npc", pts, a) - b[:, None, :]
    viol = np.where(ok[:, None, :], viol, -np.inf)
    worst = viol.max(axis=-1, initial=-np.inf)             # (n, P)
    tol = FEASIBLE_EPS * (1.0 + np.abs(b).max(axis=-1, initial=0.0))
    feasible = usable & (worst <= tol[:, None])
    cost = ((pts - u0[:, None, :]) ** 2).sum(axis=-1)
    best = np.argmin(np.where(feasible, cost, np.inf), axis=1)
    least = np.argmin(np.where(usable, worst, np.inf), axis=1)
    pick = np.where(feasible.any(axis=1), best, least)
    out: NDArray[np.float64] = np.take_along_axis(pts, pick[:, None, None], axis=1)[:, 0, :]
    return out


def barrier_velocity(nominal: ArrayLike, neighbours: ArrayLike, neighbour_valid: ArrayLike,
                     obstacles: ArrayLike, obstacle_valid: ArrayLike, radius: float,
                     margin: float, gain: float, v_max: float) -> NDArray[np.float64]:
    """The barrier-certified velocity of each robot (module docstring).

    Args:
        nominal: Shape ``(n, 2)``, the law's velocity before safety, units/s.
        neighbours, neighbour_valid, obstacles, obstacle_valid: As in ``constraints``.
        radius, margin, gain, v_max: As in ``constraints``.

    Returns:
        Shape ``(n, 2)``, units/s, each at most v_max long.

    Examples:
        >>> v = barrier_velocity([[1.0, 0.0]], [[[1.0, 0.0]]], [[True]], np.zeros((1, 0, 2)),
        ...                      np.zeros((1, 0), bool), 0.25, 0.0, 2.0, 1.0)
        >>> np.round(v, 6)  # D = 0.5, h = 0.75: q·u <= 2·0.75/4
        array([[0.375, 0.   ]])
    """
    u0 = np.asarray(nominal, dtype=np.float64).reshape(-1, 2)
    a, b, ok = constraints(neighbours, neighbour_valid, obstacles, obstacle_valid, radius,
                           margin, gain, v_max)
    u = project(u0, a, b, ok)
    speed = np.sqrt((u * u).sum(axis=-1))
    scale = np.minimum(1.0, v_max / np.where(speed > 0.0, speed, 1.0))
    out: NDArray[np.float64] = u * scale[:, None]
    return out
