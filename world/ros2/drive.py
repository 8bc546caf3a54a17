"""Compass-frame velocity -> body-frame Twist, for holonomic and differential-drive robots.

Rules:
1. Pure broadcasting numpy: no clock, no I/O. Shapes ``(n, 2)`` velocities, ``(n,)`` yaws.
2. Holonomic: the body twist is the compass velocity rotated by ``-yaw``; no turning.
3. Differential drive (unicycle law): heading error ``e = wrap(atan2(u) - yaw)``; forward speed
   ``|u| * cos e`` while ``|e| <= align_angle`` (else 0: turn in place first), capped at
   ``max_linear``; turn rate ``k_turn * e`` capped at ``max_angular``. A zero command gives
   exactly zero (no turning in place at rest).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray


@dataclass(frozen=True)
class DriveLimits:
    """Limits of the unicycle law.

    Attributes:
        max_linear: Largest forward speed, units/s.
        max_angular: Largest turn rate, rad/s.
        k_turn: Turn-rate gain, 1/s (rad/s per rad of heading error).
        align_angle: Largest heading error, rad, at which the robot drives forward (<= pi/2).
    """

    max_linear: float = 0.5
    max_angular: float = 2.0
    k_turn: float = 3.0
    align_angle: float = 0.5


def wrap(angle: ArrayLike) -> NDArray[np.float64]:
    """Angles wrapped into ``[-pi, pi)``."""
    a = np.asarray(angle, dtype=np.float64)
    return (a + np.pi) % (2 * np.pi) - np.pi


def holonomic(vel: ArrayLike, yaw: ArrayLike) -> NDArray[np.float64]:
    """Body twists ``(vx, vy, wz)``, shape ``(n, 3)``: ``vel`` (n, 2) rotated by ``-yaw``."""
    v = np.asarray(vel, dtype=np.float64).reshape(-1, 2)
    c, s = np.cos(yaw), np.sin(yaw)
    out = np.zeros((len(v), 3))
    out[:, 0] = c * v[:, 0] + s * v[:, 1]
    out[:, 1] = -s * v[:, 0] + c * v[:, 1]
    return out


def unicycle(vel: ArrayLike, yaw: ArrayLike, limits: DriveLimits) -> NDArray[np.float64]:
    """Body twists ``(v, 0, w)``, shape ``(n, 3)``, of the unicycle law (module rule 3)."""
    v = np.asarray(vel, dtype=np.float64).reshape(-1, 2)
    speed = np.hypot(v[:, 0], v[:, 1])
    moving = speed > 0
    err = np.where(moving, wrap(np.arctan2(v[:, 1], v[:, 0]) - yaw), 0.0)
    out = np.zeros((len(v), 3))
    ahead = np.abs(err) <= limits.align_angle
    out[:, 0] = np.where(ahead, np.minimum(speed * np.cos(err), limits.max_linear), 0.0)
    out[:, 2] = np.clip(limits.k_turn * err, -limits.max_angular, limits.max_angular)
    return out
