"""How fast a robot goes: the speed models, the cap toward p_g, the obstacle term, the clip.

Rules:
1. Pure, broadcasting numpy: no clock, no RNG, no I/O. These are pieces of the law in
   ``agents.controller`` (which re-exports them); ``tfa audit`` calls them for the part of
   the check that does not depend on the period.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from agents.avoidance import repulsion
from agents.params import Params
from agents.vec import norm

#: ``settle`` goes at most this fraction of the way to p_g in one period (the paper: all of it).
SETTLE_STEP = 0.5


def cruise_speed(goal_distance: ArrayLike, params: Params) -> NDArray[np.float64]:
    """The speed model toward p_g before the one-period overshoot cap, units/s.

    Args:
        goal_distance: Shape ``(n,)``, |p_g|, units.
        params: ``constant``: v_max; ``proportional``: min(v_max, gain·|p_g|).

    Returns:
        Shape ``(n,)``.
    """
    gdist = np.asarray(goal_distance, dtype=np.float64)
    if params.speed_model == "constant":
        return np.full(gdist.shape, params.v_max)
    speed: NDArray[np.float64] = np.minimum(params.v_max, params.gain * gdist)
    return speed


def goal_speed_cap(goal_distance: ArrayLike, params: Params) -> NDArray[np.float64]:
    """The most speed toward p_g, units/s: |p_g|/period, so a command held for one period
    never overshoots p_g; with ``settle``, ``SETTLE_STEP``·|p_g|/period (half-way).

    Args:
        goal_distance: Shape ``(n,)``, |p_g|, units.
        params: Gives the period and the arrival rule.
    """
    step = SETTLE_STEP if params.arrival == "settle" else 1.0
    cap: NDArray[np.float64] = step * np.asarray(goal_distance, dtype=np.float64) / params.period
    return cap


def obstacle_velocity(obstacle_points: ArrayLike, valid: ArrayLike,
                      params: Params) -> NDArray[np.float64]:
    """The obstacle term v_max · repulsion (Eq. 1–2) added to the TFA velocity, units/s.

    Args:
        obstacle_points: Shape ``(n, M, 2)``, nearest obstacle points, robot frame, units.
        valid: Shape ``(n, M)``, bool.
        params: Gives v_max and the margin d.

    Returns:
        Shape ``(n, 2)``.
    """
    return params.v_max * repulsion(obstacle_points, params.margin, valid)


def clip_speed(velocity: ArrayLike, v_max: float) -> NDArray[np.float64]:
    """Scales each velocity down to at most ``v_max`` (units/s), keeping its direction.

    Args:
        velocity: Shape ``(..., 2)``, units/s.
        v_max: Top speed, units/s.
    """
    vel = np.asarray(velocity, dtype=np.float64)
    speed = norm(vel)
    clipped: NDArray[np.float64] = vel * np.minimum(
        1.0, v_max / np.where(speed > 0, speed, 1.0))[..., None]
    return clipped
