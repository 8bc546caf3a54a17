"""What a robot senses, computed from ground truth: one rule for every world implementation.

Rules:
1. Pure numpy (and scipy's cKDTree as the spatial index): no clock, no RNG, no I/O. Sensor
   noise, dropout and compass bias are applied by the caller (``world.sensor_model``).
2. Output is in the sensing robot's compass frame: robot at the origin, x east, y north.
3. A robot senses every other body whose distance is <= SR (self excluded), and, for each disc
   obstacle whose nearest point is within SR, that nearest point. For a robot on or inside a
   disc the nearest point of the closed disc is the robot itself, i.e. (0, 0).
4. Neighbours are listed in increasing body index, so sensing is deterministic.
5. ``candidates`` is the one place positions become a robot's candidates: the relative vector
   p_j − p_i (the robot's compass frame) and the SR rule ``norm(p_j − p_i) <= SR`` (inclusive,
   ``agents.vec.norm``). The world's replies, the batch simulator, the ensemble, the metrics
   and the views all call it; a spatial index only proposes bodies, it never decides who is
   within SR. The flocking half disc SA_d is the law's (``agents.controller.half_disc``).
6. ``SpatialIndex`` builds a tree only over more than ``PROPOSE_ALL`` present bodies; over
   fewer it proposes every one of them to every robot, in increasing index, and ``candidates``
   decides as always: the same bodies, in the same order. Why: the world rebuilds its index
   every tick, and at 20 bodies building and querying the tree cost 690 µs of CPU a tick
   with the caches cold (the tick's first touch), the SR rule over every body 495 µs
   (``within_all`` for all; the crossover is near 100 bodies).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from agents.vec import norm

#: Relative slack of a spatial index's ball query: it proposes, ``candidates`` decides.
BALL_SLACK = 1e-9
#: Up to this many present bodies a ``SpatialIndex`` proposes them all (rule 6).
PROPOSE_ALL = 64


@dataclass(frozen=True)
class Candidates:
    """Each robot's candidate bodies, in its own compass frame.

    Attributes:
        rel: Shape ``(r, K, 2)``, p_j − p_i, units (padding rows hold the robot itself: 0).
        dist: Shape ``(r, K)``, ``norm(rel)``, units.
        valid: Shape ``(r, K)``, bool: a real body, not the robot itself, within SR.
    """

    rel: NDArray[np.float64]
    dist: NDArray[np.float64]
    valid: NDArray[np.bool_]


def candidates(positions: ArrayLike, rows: ArrayLike, index: ArrayLike,
               sr: float) -> Candidates:
    """The candidates of robots ``rows`` among the bodies ``index``, by the SR rule (rule 5).

    Args:
        positions: Shape ``(n, 2)``, world frame, units.
        rows: Shape ``(r,)``, the sensing robots.
        index: Shape ``(r, K)``, proposed body indices per robot; entries outside ``0..n-1``
            and the robot itself are padding.
        sr: Sensing range, units; a body at exactly SR is sensed.

    Returns:
        The ``Candidates``.
    """
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    me = np.asarray(rows, dtype=np.intp)
    idx = np.asarray(index).reshape(len(me), -1)
    real = (idx >= 0) & (idx < len(pos)) & (idx != me[:, None])
    rel = pos[np.where(real, idx, me[:, None])] - pos[me][:, None, :]
    dist = norm(rel)
    return Candidates(rel=rel, dist=dist, valid=real & (dist <= sr))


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
        self._tree = (cKDTree(self.positions[self._rows]) if len(self._rows) > PROPOSE_ALL
                      else None)  # else every present body is proposed (rule 6)

    def within(self, i: int, sr: float) -> NDArray[np.intp]:
        """Indices of the present bodies other than ``i`` within ``sr`` of body ``i``, sorted
        (the tree proposes within a hair more than SR; ``candidates`` decides). One point's
        query, not ``within_all``'s batched one: this is the per-query sense path."""
        if self._tree is None:
            hits = self._rows
        else:
            near = self._tree.query_ball_point(self.positions[i], sr * (1.0 + BALL_SLACK))
            hits = self._rows[np.asarray(near, dtype=np.intp)]
            hits.sort()
        keep = candidates(self.positions, [i], hits[None, :], sr).valid[0]
        within: NDArray[np.intp] = hits[keep]
        return within

    def within_all(self, sr: float, rows: ArrayLike | None = None
                   ) -> tuple[NDArray[np.intp], Candidates]:
        """``within`` for many robots at once: one tree query, one ``candidates`` call.

        Args:
            sr: Sensing range, units.
            rows: Shape ``(r,)``, the sensing bodies (present or not); None means all.

        Returns:
            ``(index, candidates)``: shape ``(r, K)`` proposed body indices in increasing
            order (-1 for padding) and their ``Candidates``; row k's bodies within SR are
            ``index[k][candidates.valid[k]]``, their relative positions
            ``candidates.rel[k][candidates.valid[k]]``.
        """
        me = (np.arange(len(self.positions)) if rows is None
              else np.asarray(rows, dtype=np.intp).reshape(-1))
        if not len(self._rows) or not len(me):
            index = np.full((len(me), 1), -1, dtype=np.intp)
        elif self._tree is None:  # rule 6
            index = np.broadcast_to(self._rows, (len(me), len(self._rows)))
        else:  # sorted tree rows map to sorted bodies: self._rows increases
            near = self._tree.query_ball_point(self.positions[me], sr * (1.0 + BALL_SLACK),
                                               return_sorted=True)
            index = _padded(near, self._rows)
        return index, candidates(self.positions, me, index, sr)


def _padded(lists: Sequence[Sequence[int]], rows: NDArray[np.intp] | None = None
            ) -> NDArray[np.intp]:
    """Sorted proposed body lists (a tree's ``return_sorted`` answer) as one array, -1 for
    padding; ``rows`` maps tree rows to bodies (increasing), None for the identity."""
    counts = np.fromiter((len(hits) for hits in lists), dtype=np.intp, count=len(lists))
    flat = np.fromiter(itertools.chain.from_iterable(lists), dtype=np.intp,
                       count=int(counts.sum()))
    index = np.full((len(lists), max(int(counts.max(initial=0)), 1)), -1, dtype=np.intp)
    index[np.arange(index.shape[1]) < counts[:, None]] = flat if rows is None else rows[flat]
    return index


def relative_velocities(velocities: ArrayLike, i: int, rows: ArrayLike) -> NDArray[np.float64]:
    """What body ``i`` measures of the bodies ``rows``: v_j − v_i, shape ``(k, 2)``, units/s.

    Args:
        velocities: Shape ``(n, 2)``, every body's velocity (the one applied in the last tick),
            world frame = compass frame, units/s.
        i: The sensing body.
        rows: Shape ``(k,)``, the bodies it senses (``SpatialIndex.within``).
    """
    vel = np.asarray(velocities, dtype=np.float64).reshape(-1, 2)
    out: NDArray[np.float64] = vel[np.asarray(rows, dtype=np.intp)] - vel[i]
    return out


def nearby(positions: ArrayLike, rows: ArrayLike, radius: float,
           sr: float) -> tuple[NDArray[np.intp], Candidates]:
    """The candidates of robots ``rows`` among the robots within ``radius`` (and SR) of them.

    What the law's safety step needs (``agents.controller.safety_range``): the bodies are
    proposed by a KD-tree within a hair more than ``min(radius, sr)`` and listed in increasing
    index, as a world reply lists them; ``candidates`` applies the SR rule.

    Args:
        positions: Shape ``(n, 2)``, world frame, units.
        rows: Shape ``(r,)``, the sensing robots.
        radius: Proposal radius, units.
        sr: Sensing range, units.

    Returns:
        ``(index, candidates)``: shape ``(r, K)`` body indices (-1 for padding), and their
        ``Candidates``, padded to the most bodies any row has.
    """
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    me = np.asarray(rows, dtype=np.intp).reshape(-1)
    reach = min(float(radius), float(sr)) * (1.0 + BALL_SLACK)
    lists = cKDTree(pos).query_ball_point(pos[me], reach, return_sorted=True) if len(me) else []
    index = _padded(lists)
    return index, candidates(pos, me, index, sr)


def sense_one(index: SpatialIndex, i: int, sr: float, obstacles: ArrayLike,
              target: ArrayLike | None) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                                 NDArray[np.float64] | None]:
    """What body ``i`` senses: ``sense_one_rows`` without the rows."""
    return sense_one_rows(index, i, sr, obstacles, target)[1:]


def sense_one_rows(index: SpatialIndex, i: int, sr: float, obstacles: ArrayLike,
                   target: ArrayLike | None
                   ) -> tuple[NDArray[np.intp], NDArray[np.float64], NDArray[np.float64],
                              NDArray[np.float64] | None]:
    """What body ``i`` senses, and which bodies it senses (one tree query for both).

    Args:
        index: The spatial index of the current positions.
        i: Row of the sensing body in ``index.positions``.
        sr: Sensing range, units.
        obstacles: Shape ``(m, 3)`` discs.
        target: Shape ``(2,)`` world-frame target, or None.

    Returns:
        ``(rows (k,), neighbours (k, 2), obstacle_points (m', 2), target_rel (2,) or None)``:
        the sensed bodies' rows in ``index.positions`` (increasing), then what is sensed,
        robot frame, units.
    """
    me = index.positions[i]
    rows = index.within(i, sr)
    neighbours = index.positions[rows] - me
    pts, valid = obstacle_points(me[None], obstacles, sr)
    rel_target = None if target is None else np.asarray(target, dtype=np.float64) - me
    return rows, neighbours, pts[0][valid[0]], rel_target


def robot_at(index: NDArray[np.intp], col: NDArray[np.intp]) -> NDArray[np.intp]:
    """Body index at column ``col`` of each row of ``index``; -1 where ``col`` < 0."""
    picked = np.take_along_axis(index, np.maximum(col, 0)[:, None], axis=1)[:, 0]
    out: NDArray[np.intp] = np.where(col >= 0, picked, -1).astype(np.intp)
    return out
