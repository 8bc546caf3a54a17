"""The world's kinematics: one fixed physics tick, zero-order hold, speed limit, watchdog.

Rules:
1. Pure broadcasting numpy: no clock, no RNG, no I/O, no Zenoh. The caller passes command ages
   measured on its own clock.
2. A body moves by ``vel * dt`` per tick, where ``vel`` is its latest command held unchanged
   for the whole tick (zero-order hold), its norm clamped to ``v_max`` (direction kept).
3. A body gets zero velocity when it has never been commanded, when its latest command is older
   than ``watchdog`` seconds, or when it is not ``moving`` (its agent is gone).
4. It knows nothing of sensing, agents or the wire format.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray


def clamp_speed(vel: ArrayLike, v_max: float) -> NDArray[np.float64]:
    """Scales every row whose norm exceeds ``v_max`` down to norm ``v_max``.

    Args:
        vel: Shape ``(n, 2)`` velocities, units/s.
        v_max: Speed limit, units/s (> 0).

    Returns:
        Shape ``(n, 2)``; rows within the limit are returned unchanged (bit for bit).
    """
    v = np.asarray(vel, dtype=np.float64).reshape(-1, 2)
    speed = np.hypot(v[:, 0], v[:, 1])
    over = speed > v_max
    scale = np.where(over, v_max / np.where(over, speed, 1.0), 1.0)
    return np.where(over[:, None], v * scale[:, None], v)


def applied_velocity(cmd_vel: ArrayLike, cmd_age: ArrayLike, moving: ArrayLike, v_max: float,
                     watchdog: float) -> NDArray[np.float64]:
    """The velocity each body moves with during the next tick.

    Args:
        cmd_vel: Shape ``(n, 2)``, latest commanded velocities, units/s.
        cmd_age: Shape ``(n,)``, seconds since each latest command arrived; ``inf`` for a body
            never commanded.
        moving: Shape ``(n,)`` bool; False forces zero velocity (a body whose agent is gone).
        v_max: Speed limit, units/s.
        watchdog: Largest command age still obeyed, s.

    Returns:
        Shape ``(n, 2)`` velocities, units/s.
    """
    fresh = (np.asarray(cmd_age, dtype=np.float64) <= watchdog) & np.asarray(moving, dtype=bool)
    return np.where(fresh[:, None], clamp_speed(cmd_vel, v_max), 0.0)


def advance(pos: ArrayLike, vel: ArrayLike, dt: float) -> NDArray[np.float64]:
    """One zero-order-hold tick: ``pos + vel * dt``.

    Args:
        pos: Shape ``(n, 2)`` positions, units.
        vel: Shape ``(n, 2)`` applied velocities, units/s.
        dt: Tick length, s.

    Returns:
        Shape ``(n, 2)`` new positions.
    """
    p = np.asarray(pos, dtype=np.float64)
    new = np.multiply(np.asarray(vel, dtype=np.float64), dt)
    if new.shape != p.shape:
        return p + new
    return np.add(p, new, out=new)  # the same sum, without a second new array
