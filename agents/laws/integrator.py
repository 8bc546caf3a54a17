"""The step from a double integrator's acceleration to a velocity command, shared by baselines.

Rules:
1. Pure, broadcasting numpy: no clock, no RNG, no I/O.
2. Laws written for point masses (q̇ = p, ṗ = u: Olfati-Saber's agents, Reynolds' boids) run on
   robots that take velocity commands held for one control period T. The command is one
   explicit Euler step of ṗ = u from the robot's own measured velocity, then the speed limit:
   v_cmd = clip(p + T·u, v_max). The measured velocity is the integrator's state, so the law
   itself keeps none (velocity in, command out).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from agents.controller import clip_speed


def step_velocity(velocity: ArrayLike, acceleration: ArrayLike, period: ArrayLike,
                  v_max: float) -> NDArray[np.float64]:
    """v_cmd = clip(p + T·u, v_max).

    Args:
        velocity: Shape ``(..., 2)``, the robot's measured velocity p, units/s.
        acceleration: Shape ``(..., 2)``, the law's u, units/s².
        period: Scalar or shape ``(...)``, the control period T, s.
        v_max: Top speed, units/s.

    Returns:
        Shape ``(..., 2)``, units/s.

    Examples:
        >>> step_velocity([1.0, 0.0], [0.0, 10.0], 0.1, 2.0)
        array([1., 1.])
    """
    p = np.asarray(velocity, dtype=np.float64)
    u = np.asarray(acceleration, dtype=np.float64)
    t = np.asarray(period, dtype=np.float64)[..., None]
    return clip_speed(p + t * u, v_max)
