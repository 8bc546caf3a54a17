"""Neighbour selection of TFA for swarms of more than three robots (paper, section IV).

Rules:
1. Pure numpy: no clock, no RNG, no I/O.
2. Points are sensed positions in the robot frame (robot at the origin), shape ``(k, 2)``.

The rule: s1 is the sensed robot nearest to the robot; s2 is the one (other than s1) that
minimises the path length robot → s2 → s1, i.e. |p_j| + |p_j − p_s1|. The paper allows any
choice among ties; we take the lowest index, in both forms below, so they always agree as long
as candidates are listed in increasing body index (the world lists sensed robots that way, and
the batch simulator must present its candidate sets in that order too).

Two forms:
* ``select_pair(points)``: one robot, exact, with the pruning bound: since the path length is at
  least |p_j|, a candidate farther than the best total so far cannot win.
* ``select_pairs(points, valid)``: a batch over padded candidate sets, shape ``(..., K, 2)``,
  exact for the candidates it is given. Callers that cut candidates (e.g. the K nearest) must
  check ``prune_certified`` on the best path (``pair_costs``) to know that no robot outside the
  cut could have won.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from agents.vec import norm, norm_xy


def select_pair(points: ArrayLike) -> tuple[int, int] | None:
    """Selects TFA's two neighbours among sensed points.

    Args:
        points: Shape ``(k, 2)``, sensed positions in the robot frame, units.

    Returns:
        ``(i1, i2)``, indices into ``points`` of s1 and s2, or None when k < 2.

    Examples:
        >>> select_pair([[3.0, 0.0], [1.0, 0.0], [0.0, 2.0]])  # 2 + √5 < 3 + 2
        (1, 2)
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if len(pts) < 2:
        return None
    dist = norm(pts)
    order = np.argsort(dist, kind="stable")  # ties keep index order
    i1 = int(order[0])
    best_total = np.inf
    best = -1
    for j in order[1:]:
        if dist[j] > best_total:  # path >= |p_j| > best: no later candidate can win
            break
        total = dist[j] + norm(pts[j] - pts[i1])
        if total < best_total or (total == best_total and j < best):
            best_total, best = total, int(j)
    return i1, best


def select_pairs(points: ArrayLike, valid: ArrayLike) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Batch form of ``select_pair`` over padded candidate sets.

    Args:
        points: Shape ``(..., K, 2)``, candidate positions in each robot's frame, units.
        valid: Shape ``(..., K)``, bool; False marks padding or excluded candidates.

    Returns:
        ``(i1, i2)``, each of shape ``(...)``: indices along the K axis, -1 where a robot has
        fewer than one (i1) or two (i2) valid candidates.
    """
    i1, i2, _, _ = pair_costs(points, valid)
    return i1, i2


def pair_costs(points: ArrayLike, valid: ArrayLike
               ) -> tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.float64],
                          NDArray[np.float64]]:
    """``select_pairs`` with the costs it minimised, for callers that certify a selection.

    Args:
        points: Shape ``(..., K, 2)``, candidate positions in each robot's frame, units.
        valid: Shape ``(..., K)``, bool.

    Returns:
        ``(i1, i2, dist, total)``: the selection as in ``select_pairs``; ``dist`` (..., K) each
        candidate's distance (inf where not valid), the cost of s1; ``total`` (..., K) each
        candidate's path |p_j| + |p_j − p_s1| (inf where not valid and at s1), the cost of s2.
    """
    pts = np.asarray(points, dtype=np.float64)
    ok = np.asarray(valid, dtype=bool)
    if pts.shape[-2] == 0:
        none = np.full(pts.shape[:-2], -1, dtype=np.intp)
        empty = np.zeros(pts.shape[:-1])
        return none, none.copy(), empty, empty.copy()
    dist = np.where(ok, norm(pts), np.inf)
    i1 = np.argmin(dist, axis=-1)
    s1 = np.take_along_axis(pts, i1[..., None, None], axis=-2)
    total = dist + norm_xy(pts[..., 0] - s1[..., 0], pts[..., 1] - s1[..., 1])
    k = pts.shape[-2]
    not_s1 = np.arange(k) != i1[..., None]
    total = np.where(ok & not_s1, total, np.inf)
    i2 = np.argmin(total, axis=-1)
    count = ok.sum(axis=-1)
    i1 = np.where(count >= 1, i1, -1)
    i2 = np.where(count >= 2, i2, -1)
    return i1, i2, dist, total


def prune_certified(total: ArrayLike, cut_radius: ArrayLike,
                    slack: float = 0.0) -> NDArray[np.bool_]:
    """Whether a selection made among the candidates within ``cut_radius`` is exact.

    Any robot outside the cut is farther than ``cut_radius``, so its path length exceeds it;
    if the best total found is at most ``cut_radius``, no robot outside could have won (ties at
    exactly the radius are counted as uncertified, to keep lowest-index tie-breaking exact).

    Args:
        total: Shape ``(...)``, best path length found among the candidates (inf if none).
        cut_radius: Shape ``(...)``, distance of the nearest robot left out of the candidates
            (inf when none was left out), or a lower bound of it.
        slack: Relative margin the total must stay below the cut by (for callers whose
            distances carry rounding, e.g. a cut bounded from positions that have moved).

    Returns:
        Shape ``(...)``, bool.
    """
    total = np.asarray(total, dtype=np.float64)
    cut = np.asarray(cut_radius, dtype=np.float64)
    certified: NDArray[np.bool_] = np.isinf(cut) | (total < cut * (1.0 - slack))
    return certified
