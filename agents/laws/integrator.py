"""The step from a double integrator's acceleration to a velocity command, shared by baselines.

Rules:
1. Pure, broadcasting numpy: no clock, no RNG, no I/O.
2. Laws written for point masses (q̇ = p, ṗ = u: Olfati-Saber's agents, Reynolds' boids) run on
   robots that take velocity commands held for one control period T. A law gives its input as
   u = f − M·p: ``drive`` f (units/s², all that does not scale with the robot's own velocity)
   and ``damping`` M (1/s, shape (2, 2), the part linear in its own velocity p; zero for
   Reynolds). The command is one semi-implicit Euler step from the robot's measured velocity,
   with the damping taken at the end of the step, then the speed limit:
   v_cmd = clip((I + T·M)⁻¹ (p + T·f), v_max).
   For M = 0 it is the explicit step p + T·u. With M, the step is stable for every T (M is
   symmetric and positive semi-definite, so I + T·M is invertible and shrinks p), where the
   explicit step diverges once T·‖M‖ > 2, e.g. a robot with ten neighbours of Olfati-Saber's
   consensus term at T = 0.1 s. Both equal the continuous law as T → 0.
3. The measured velocity is the integrator's state, so the law itself keeps none (velocity in,
   command out).
4. ``stepped_decision`` is a baseline's whole decision after its input: the step, then the
   law's safety step (``agents.controller.safe_velocity``) on the same sensed points, and a
   ``Decision`` whose goal is where the command heads within one period (no pair selected).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from agents.controller import Decision, Params, clip_speed, safe_velocity


def step_velocity(velocity: ArrayLike, drive: ArrayLike, period: ArrayLike, v_max: float,
                  damping: ArrayLike | None = None) -> NDArray[np.float64]:
    """v_cmd = clip((I + T·M)⁻¹ (p + T·f), v_max) (rule 2).

    Args:
        velocity: Shape ``(..., 2)``, the robot's measured velocity p, units/s.
        drive: Shape ``(..., 2)``, f, units/s².
        period: Scalar or shape ``(...)``, the control period T, s.
        v_max: Top speed, units/s.
        damping: Shape ``(..., 2, 2)``, M (symmetric, positive semi-definite), 1/s; None: 0.

    Returns:
        Shape ``(..., 2)``, units/s.

    Examples:
        >>> step_velocity([1.0, 0.0], [0.0, 10.0], 0.1, 2.0)
        array([1., 1.])
        >>> step_velocity([1.0, 0.0], [0.0, 0.0], 0.1, 2.0, 10.0 * np.eye(2))  # halves p
        array([0.5, 0. ])
    """
    p = np.asarray(velocity, dtype=np.float64)
    f = np.asarray(drive, dtype=np.float64)
    t = np.asarray(period, dtype=np.float64)[..., None]
    rhs = p + t * f
    if damping is None:
        return clip_speed(rhs, v_max)
    m = np.asarray(damping, dtype=np.float64) * t[..., None]
    a, b, c, d = 1.0 + m[..., 0, 0], m[..., 0, 1], m[..., 1, 0], 1.0 + m[..., 1, 1]
    det = a * d - b * c
    out = np.stack([d * rhs[..., 0] - b * rhs[..., 1], a * rhs[..., 1] - c * rhs[..., 0]],
                   axis=-1) / det[..., None]
    return clip_speed(out, v_max)


def stepped_decision(velocity: ArrayLike, drive: ArrayLike, neighbours: ArrayLike,
                     neighbour_valid: ArrayLike, obstacles: ArrayLike, obstacle_valid: ArrayLike,
                     params: Params, damping: ArrayLike | None = None) -> Decision:
    """A baseline's decision for n robots from its input (rule 4).

    Args:
        velocity: Shape ``(n, 2)``, each robot's measured velocity, units/s.
        drive: Shape ``(n, 2)``, f, units/s².
        neighbours, neighbour_valid, obstacles, obstacle_valid: As
            ``agents.controller.decide_batch`` (obstacles of any shape holding n rows of points).
        params: The control parameters (period T, v_max, safety).
        damping: Shape ``(n, 2, 2)``, M, 1/s; None: 0.

    Returns:
        The ``Decision``: ``goal`` is v_cmd·T; ``i1``/``i2`` are -1.
    """
    p = np.asarray(velocity, dtype=np.float64)
    n = p.shape[0]
    vel = step_velocity(p, drive, params.period, params.v_max, damping)
    obs = np.asarray(obstacles, dtype=np.float64).reshape(n, -1, 2)
    vel = safe_velocity(vel, neighbours, neighbour_valid, obs, obstacle_valid, params)
    none = np.full(n, -1, dtype=np.intp)
    return Decision(velocity=vel, goal=vel * params.period, i1=none, i2=none.copy())
