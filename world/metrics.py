"""Formation metrics of a swarm, computed from robot positions only.

Rules:
1. Pure numpy (and scipy's cKDTree / csgraph as the spatial tools): no clock, no RNG, no I/O
   (a caller's progress callback aside).
   Inputs are world-frame positions, so the metrics work on any recording (``tfa sim`` or
   ``tfa spawn``) and know nothing of who produced it.
2. Rows with a non-finite coordinate (a robot absent from a frame) are ignored, never counted.
3. Every choice the paper leaves open is a parameter with the default written down here:

   * Neighbours: each robot's (s1, s2) are the ones the scenario's own law selects
     (``world.selection.selected_pairs``): in aggregation, s1 nearest and s2 minimising
     |p_j| + |p_j - p_s1| among the robots within SR (inclusive), lowest index on ties; in
     flocking (with the scenario's ``Params`` and target), the same among the half disc SA_d
     toward the target, with a virtual s1 (no edge) when one robot is ahead. Without
     ``params``, the aggregation rule.
   * Neighbour edges: the undirected pairs {i, s1(i)} and {i, s2(i)}, each counted once.
   * Aggregations: connected components of the graph whose edges are the neighbour edges
     (robots coupled by TFA: one selected the other) and every pair closer than ``link``,
     default 1.1·d_u (robots touching in the lattice, with 10% slack). A plain distance rule
     at 2·d_u was tried first and rejected: it merges groups that TFA keeps apart (e.g. a
     triangle 1.3·d_u from a second group, neither selecting the other, is two aggregations
     to the eye and to the dynamics). Without the lattice contacts, two triangles that touch
     at d_u but happen to select only within themselves would count as two.
   * Convergence: a frame is *in tolerance* when every robot's two neighbour distances lie
     within ``tol`` (default 5%) of d_u; the time to converge is the first frame time after which
     every frame stays in tolerance for at least ``window`` seconds (default 5 s) and until the
     end of the run (None if that never happens).
4. Obstacles are closed discs ``(cx, cy, radius)``; clearance is the distance to the disc surface,
   negative inside (penetration).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from agents.controller import Params
from world.selection import selected_pairs

DEFAULT_TOL = 0.05
DEFAULT_WINDOW = 5.0
#: Contact distance of the aggregation rule, in units of d_u.
DEFAULT_LINK = 1.1


def _finite(positions: ArrayLike) -> NDArray[np.float64]:
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    return pos[np.isfinite(pos).all(axis=1)]


def select_neighbours(positions: ArrayLike, sr: float, k: int = 16, *,
                      params: Params | None = None,
                      target: ArrayLike | None = None) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Each robot's TFA neighbours (s1, s2) as the law selects them (rule 3), exact.

    Args:
        positions: Shape ``(n, 2)``, world frame, units; rows must be finite.
        sr: Sensing range, units; a robot exactly at SR is sensed.
        k: Initial number of candidates per robot (speed only).
        params: The scenario's law (``Scenario.params()``); None means aggregation.
        target: Shape ``(2,)``, the flocking target (with a flocking ``params``).

    Returns:
        ``(i1, i2)``, each shape ``(n,)``: row indices of s1 and s2, -1 where a robot senses
        fewer than one (i1) or two (i2) robots, or where s1 is flocking's virtual point.
    """
    return selected_pairs(positions, sr, params, target, k)


def neighbour_distances(positions: ArrayLike, i1: ArrayLike, i2: ArrayLike) -> NDArray[np.float64]:
    """Distances of each robot to its s1 and s2.

    Args:
        positions: Shape ``(n, 2)``, units.
        i1, i2: Shape ``(n,)``, rows of s1 and s2 (-1 for none).

    Returns:
        Shape ``(n, 2)``: ``|p - p_s1|``, ``|p - p_s2|``; NaN where the neighbour is absent.
    """
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    out = np.full((len(pos), 2), np.nan)
    for col, sel in enumerate((np.asarray(i1), np.asarray(i2))):
        has = sel >= 0
        out[has, col] = np.hypot(*(pos[sel[has]] - pos[has]).T)
    return out


def triangle_sides(positions: ArrayLike, i1: ArrayLike, i2: ArrayLike) -> NDArray[np.float64]:
    """Side lengths of each robot's triangle (robot, s1, s2).

    Returns:
        Shape ``(n, 3)``: ``|p s1|``, ``|p s2|``, ``|s1 s2|`` in units; NaN rows where a robot
        has fewer than two neighbours.
    """
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    i1 = np.asarray(i1)
    i2 = np.asarray(i2)
    out = np.full((len(pos), 3), np.nan)
    has = (i1 >= 0) & (i2 >= 0)
    out[has, :2] = neighbour_distances(pos, i1, i2)[has]
    out[has, 2] = np.hypot(*(pos[i1[has]] - pos[i2[has]]).T)
    return out


def edge_pairs(i1: ArrayLike, i2: ArrayLike) -> NDArray[np.intp]:
    """The undirected neighbour edges {i, s1(i)}, {i, s2(i)}, each once, shape ``(E, 2)``."""
    i1 = np.asarray(i1, dtype=np.intp)
    i2 = np.asarray(i2, dtype=np.intp)
    rows = np.arange(len(i1), dtype=np.intp)
    pairs = np.concatenate([np.stack([rows, i1], 1), np.stack([rows, i2], 1)])
    pairs = pairs[pairs[:, 1] >= 0]
    if not len(pairs):
        return np.zeros((0, 2), dtype=np.intp)
    return np.unique(np.sort(pairs, axis=1), axis=0)


def edge_fraction_within(positions: ArrayLike, i1: ArrayLike, i2: ArrayLike, d_u: float,
                         tol: float = DEFAULT_TOL) -> float:
    """Fraction of neighbour edges whose length lies in ``[d_u(1 - tol), d_u(1 + tol)]``.

    Returns:
        A number in [0, 1]; NaN when there is no edge.
    """
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    pairs = edge_pairs(i1, i2)
    if not len(pairs):
        return float("nan")
    length = np.hypot(*(pos[pairs[:, 0]] - pos[pairs[:, 1]]).T)
    return float(np.mean(np.abs(length - d_u) <= tol * d_u))


def aggregation_labels(positions: ArrayLike, link: float,
                       pairs: ArrayLike | None = None) -> NDArray[np.intp]:
    """Connected components of "distance <= link" plus the extra edges ``pairs``.

    Args:
        positions: Shape ``(n, 2)``, finite, units.
        link: Largest distance at which two robots count as linked, units.
        pairs: Optional shape ``(E, 2)`` row indices of further edges (e.g. ``edge_pairs``).

    Returns:
        Shape ``(n,)``: component labels 0..c-1.
    """
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    n = len(pos)
    if n == 0:
        return np.zeros(0, dtype=np.intp)
    near = cKDTree(pos).query_pairs(link, output_type="ndarray").reshape(-1, 2)
    extra = np.zeros((0, 2), np.intp) if pairs is None else np.asarray(pairs).reshape(-1, 2)
    edges = np.concatenate([near, extra]).astype(np.intp)
    graph = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
    _, labels = connected_components(graph, directed=False)
    out: NDArray[np.intp] = np.asarray(labels, dtype=np.intp)
    return out


def count_aggregations(positions: ArrayLike, link: float, pairs: ArrayLike | None = None) -> int:
    """Number of components of ``aggregation_labels`` (rows must be finite)."""
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    return len(np.unique(aggregation_labels(pos, link, pairs))) if len(pos) else 0


def aggregations(positions: ArrayLike, sr: float, d_u: float, link: float | None = None, *,
                 params: Params | None = None, target: ArrayLike | None = None) -> int:
    """Number of aggregations by the rule of this module (neighbour edges + contacts).

    Args:
        positions: Shape ``(n, 2)``, units; non-finite rows are ignored.
        sr: Sensing range, units (for the neighbour selection).
        d_u: Desired side length, units.
        link: Contact distance, units; None means ``DEFAULT_LINK``·d_u.
        params, target: The law whose edges count (``select_neighbours``).
    """
    pos = _finite(positions)
    i1, i2 = select_neighbours(pos, sr, params=params, target=target)
    return count_aggregations(pos, DEFAULT_LINK * d_u if link is None else link,
                              edge_pairs(i1, i2))


def min_pairwise_distance(positions: ArrayLike) -> float:
    """Smallest distance between two robots (inf for fewer than two), units."""
    pos = _finite(positions)
    if len(pos) < 2:
        return float("inf")
    dist, _ = cKDTree(pos).query(pos, k=2)
    return float(dist[:, 1].min())


def obstacle_clearance(positions: ArrayLike, obstacles: ArrayLike) -> NDArray[np.float64]:
    """Distance of every robot to every disc's surface, negative inside.

    Args:
        positions: Shape ``(..., 2)``, units.
        obstacles: Shape ``(m, 3)``: ``(cx, cy, radius)``.

    Returns:
        Shape ``(..., m)``, units.
    """
    pos = np.asarray(positions, dtype=np.float64)
    obs = np.asarray(obstacles, dtype=np.float64).reshape(-1, 3)
    rel = pos[..., None, :] - obs[:, :2]
    return np.hypot(rel[..., 0], rel[..., 1]) - obs[:, 2]


def min_obstacle_clearance(positions: ArrayLike, obstacles: ArrayLike) -> float:
    """Smallest clearance over all robots (and frames) and discs; inf without obstacles."""
    clear = obstacle_clearance(positions, obstacles)
    clear = clear[np.isfinite(clear)]
    return float(clear.min()) if clear.size else float("inf")


def centroid_distance(positions: ArrayLike, target: ArrayLike) -> float:
    """Distance from the swarm's centroid (finite rows) to ``target`` (shape ``(2,)``), units."""
    pos = _finite(positions)
    if not len(pos):
        return float("nan")
    return float(np.hypot(*(pos.mean(axis=0) - np.asarray(target, dtype=np.float64))))


def time_to_converge(times: ArrayLike, ok: ArrayLike,
                     window: float = DEFAULT_WINDOW) -> float | None:
    """First time after which ``ok`` holds at every frame, for at least ``window`` seconds.

    Args:
        times: Shape ``(T,)``, increasing frame times, s.
        ok: Shape ``(T,)``, bool, whether each frame is in tolerance.
        window: The least time the run must stay in tolerance after the returned time, s.

    Returns:
        The time of the first frame of the final all-``ok`` stretch, if that stretch lasts at
        least ``window``; else None.
    """
    t = np.asarray(times, dtype=np.float64)
    good = np.asarray(ok, dtype=bool)
    if not len(t) or not good[-1]:
        return None
    bad = np.flatnonzero(~good)
    start = 0 if not len(bad) else int(bad[-1]) + 1
    return float(t[start]) if t[-1] - t[start] >= window else None


@dataclass(frozen=True)
class FrameMetrics:
    """The metrics of one instant.

    Attributes:
        n: Robots present (finite rows).
        neighbour_error: Largest |distance to s1 or s2 - d_u| / d_u over robots (NaN if none).
        mean_side_error: Mean |side - d_u| / d_u over every robot's triangle sides (NaN if none).
        max_side_error: Largest |side - d_u| / d_u over the triangles (NaN if none).
        edges_within: Fraction of neighbour edges within ``tol`` of d_u (NaN if none).
        aggregations: Number of aggregations.
        min_distance: Smallest distance between two robots, units.
        min_clearance: Smallest obstacle clearance, units (inf without obstacles).
        target_distance: Centroid to target, units (NaN without target).
    """

    n: int
    neighbour_error: float
    mean_side_error: float
    max_side_error: float
    edges_within: float
    aggregations: int
    min_distance: float
    min_clearance: float
    target_distance: float


def _nanmax(x: NDArray[np.float64]) -> float:
    x = x[np.isfinite(x)]
    return float(x.max()) if x.size else float("nan")


def _nanmean(x: NDArray[np.float64]) -> float:
    x = x[np.isfinite(x)]
    return float(x.mean()) if x.size else float("nan")


def frame_metrics(positions: ArrayLike, sr: float, d_u: float, obstacles: ArrayLike = (),
                  target: ArrayLike | None = None, tol: float = DEFAULT_TOL,
                  link: float | None = None, params: Params | None = None) -> FrameMetrics:
    """Every metric of one instant.

    Args:
        positions: Shape ``(n, 2)``, world frame, units (non-finite rows are ignored).
        sr: Sensing range, units.
        d_u: Desired side length, units.
        obstacles: Shape ``(m, 3)`` discs.
        target: Shape ``(2,)`` or None.
        tol: Relative tolerance of ``edges_within``.
        link: Aggregation contact distance; None means ``DEFAULT_LINK``·d_u.
        params: The scenario's law, whose selected edges are measured; None: aggregation.
    """
    pos = _finite(positions)
    i1, i2 = select_neighbours(pos, sr, params=params, target=target)
    near = np.abs(neighbour_distances(pos, i1, i2) - d_u) / d_u
    sides = np.abs(triangle_sides(pos, i1, i2) - d_u) / d_u
    return FrameMetrics(
        n=len(pos), neighbour_error=_nanmax(near), mean_side_error=_nanmean(sides),
        max_side_error=_nanmax(sides), edges_within=edge_fraction_within(pos, i1, i2, d_u, tol),
        aggregations=count_aggregations(pos, DEFAULT_LINK * d_u if link is None else link,
                                        edge_pairs(i1, i2)),
        min_distance=min_pairwise_distance(pos),
        min_clearance=min_obstacle_clearance(pos, obstacles),
        target_distance=float("nan") if target is None else centroid_distance(pos, target))


@dataclass(frozen=True)
class Curves:
    """Per-frame metrics of a run, each of shape ``(T,)`` (see ``FrameMetrics``)."""

    times: NDArray[np.float64]
    neighbour_error: NDArray[np.float64]
    mean_side_error: NDArray[np.float64]
    max_side_error: NDArray[np.float64]
    edges_within: NDArray[np.float64]
    aggregations: NDArray[np.intp]
    min_distance: NDArray[np.float64]
    min_clearance: NDArray[np.float64]
    target_distance: NDArray[np.float64]


def curves(times: ArrayLike, positions: ArrayLike, sr: float, d_u: float,
           obstacles: ArrayLike = (), target: ArrayLike | None = None,
           tol: float = DEFAULT_TOL, link: float | None = None,
           on_frame: Callable[[int], None] | None = None,
           params: Params | None = None) -> Curves:
    """``frame_metrics`` at every frame of a run.

    Args:
        times: Shape ``(T,)``, s.
        positions: Shape ``(T, n, 2)``, units.
        sr, d_u, obstacles, target, tol, link, params: As in ``frame_metrics``.
        on_frame: Called with each frame's index once it is done (e.g. a progress bar).
    """
    t = np.asarray(times, dtype=np.float64).reshape(-1)
    pos = np.asarray(positions, dtype=np.float64).reshape(len(t), -1, 2)
    rows = []
    for k, p in enumerate(pos):
        rows.append(frame_metrics(p, sr, d_u, obstacles, target, tol, link, params))
        if on_frame is not None:
            on_frame(k)
    cols = {name: np.array([getattr(r, name) for r in rows], dtype=np.float64).reshape(len(t))
            for name in FrameMetrics.__dataclass_fields__ if name not in ("n", "aggregations")}
    aggs = np.array([r.aggregations for r in rows], dtype=np.intp).reshape(len(t))
    return Curves(times=t, aggregations=aggs, **cols)


def converged_at(run_curves: Curves, tol: float = DEFAULT_TOL,
                 window: float = DEFAULT_WINDOW) -> float | None:
    """Time to converge of a run: ``time_to_converge`` of "every neighbour distance within tol".

    Args:
        run_curves: The run's ``curves``.
        tol: Relative tolerance on each robot's two neighbour distances.
        window: Seconds the run must stay in tolerance.
    """
    return time_to_converge(run_curves.times, run_curves.neighbour_error <= tol, window)
