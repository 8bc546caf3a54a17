"""What a robot senses, computed from ground truth: one rule for every world implementation.

Rules:
1. Pure numpy (and scipy's cKDTree as the spatial index): no clock, no RNG, no I/O. Sensor
   noise, dropout and compass bias are applied by the caller (``world.sensor_model``).
2. Output is in the sensing robot's compass frame: robot at the origin, x east, y north.
3. A robot senses every other body whose distance is <= SR (self excluded), and, for each disc
   obstacle whose nearest point is within SR, that nearest point. For a robot on or inside a
   disc the nearest point of the closed disc is the robot itself, i.e. (0, 0).
4. Neighbours are listed in increasing body index, so sensing is deterministic.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree


def obstacle_points(positions: ArrayLike, obstacles: ArrayLike,
                    sr: float) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Nearest point of every disc obstacle, relative to every robot.

    Args:
        positions: Shape ``(n, 2)``, world frame, units.
        obstacles: Shape ``(m, 3)``: ``(cx, cy, radius)`` per disc.
        sr: Sensing range, units.

    Returns:
        ``(points, valid)``: shape ``(n, m, 2)`` relative nearest points, and shape ``(n, m)``
        bool, True where that point is within SR.
    """
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    obs = np.asarray(obstacles, dtype=np.float64).reshape(-1, 3)
    rel_c = obs[None, :, :2] - pos[:, None, :]           # robot -> centre, (n, m, 2)
    dist_c = np.hypot(rel_c[..., 0], rel_c[..., 1])      # (n, m)
    radius = obs[None, :, 2]
    outside = dist_c > radius
    scale = np.where(outside, (dist_c - radius) / np.where(outside, dist_c, 1.0), 0.0)
    points = rel_c * scale[..., None]                    # zero when on or inside the disc
    valid = np.maximum(dist_c - radius, 0.0) <= sr
    return points, valid


class SpatialIndex:
    """A KD-tree over body positions, rebuilt by the owner whenever positions change.

    Args:
        positions: Shape ``(n, 2)``, world frame, units.
        present: Optional shape ``(n,)`` bool; False bodies are invisible (removed bodies).
    """

    def __init__(self, positions: ArrayLike, present: ArrayLike | None = None) -> None:
        self.positions = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
        n = len(self.positions)
        self.present = np.ones(n, bool) if present is None else np.asarray(present, bool)
        self._rows = np.flatnonzero(self.present)
        self._tree = cKDTree(self.positions[self._rows]) if len(self._rows) else None

    def within(self, i: int, sr: float) -> NDArray[np.intp]:
        """Indices of the present bodies other than ``i`` within ``sr`` of body ``i``, sorted."""
        if self._tree is None:
            return np.zeros(0, dtype=np.intp)
        hits = self._rows[np.asarray(self._tree.query_ball_point(self.positions[i], sr),
                                     dtype=np.intp)]
        hits = hits[hits != i]
        hits.sort()
        return hits


def sense_one(index: SpatialIndex, i: int, sr: float, obstacles: ArrayLike,
              target: ArrayLike | None) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                                 NDArray[np.float64] | None]:
    """What body ``i`` senses.

    Args:
        index: The spatial index of the current positions.
        i: Row of the sensing body in ``index.positions``.
        sr: Sensing range, units.
        obstacles: Shape ``(m, 3)`` discs.
        target: Shape ``(2,)`` world-frame target, or None.

    Returns:
        ``(neighbours (k, 2), obstacle_points (m', 2), target_rel (2,) or None)``, robot frame.
    """
    me = index.positions[i]
    rows = index.within(i, sr)
    neighbours = index.positions[rows] - me
    pts, valid = obstacle_points(me[None], obstacles, sr)
    rel_target = None if target is None else np.asarray(target, dtype=np.float64) - me
    return neighbours, pts[0][valid[0]], rel_target
