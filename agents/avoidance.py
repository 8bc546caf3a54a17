"""Obstacle repulsion, paper Eq. (1)–(2).

Rules:
1. Pure, broadcasting numpy: no clock, no RNG, no I/O.
2. The robot is at the origin of its compass frame, so p_i − O = −O for a sensed point O.

v_r = (p_i − O)/|p_i − O| · r(1 − |p_i − O|/d), with r the ramp function, summed over the
nearest point O of each sensed obstacle. The result is unitless (each term lies in [0, 1]); the
controller scales it by the robot's top speed, so that a robot that touches an obstacle while
driving into it at full speed stops, as the paper describes. A point at exactly the robot's
position (robot on or inside an obstacle) has no direction and contributes nothing.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from agents.vec import norm


def ramp(x: ArrayLike) -> NDArray[np.float64]:
    """The ramp function r(x) = max(x, 0) of Eq. (2), elementwise."""
    return np.maximum(np.asarray(x, dtype=np.float64), 0.0)


def repulsion(obstacle_points: ArrayLike, margin: ArrayLike,
              valid: ArrayLike | None = None) -> NDArray[np.float64]:
    """Sums Eq. (1) over the sensed obstacle points of each robot.

    Args:
        obstacle_points: Shape ``(..., m, 2)``, nearest obstacle points in the robot frame, units.
        margin: Scalar or shape ``(...)``, the safety margin d in units (> 0).
        valid: Optional bool mask of shape ``(..., m)``; False rows (padding) are ignored.

    Returns:
        Shape ``(..., 2)``: the unitless repulsive velocity, each term's norm in [0, 1].

    Examples:
        >>> repulsion([[1.0, 0.0]], 4.0)  # obstacle 1 east, margin 4: push 0.75 west
        array([-0.75,  0.  ])
    """
    pts = np.asarray(obstacle_points, dtype=np.float64)
    margin = np.asarray(margin, dtype=np.float64)
    dist = norm(pts)
    strength = ramp(1.0 - dist / margin[..., None])
    safe = np.where(dist > 0.0, dist, 1.0)
    push = -pts / safe[..., None] * strength[..., None]
    keep = dist > 0.0
    if valid is not None:
        keep = keep & np.asarray(valid, dtype=bool)
    total: NDArray[np.float64] = np.where(keep[..., None], push, 0.0).sum(axis=-2)
    return total
