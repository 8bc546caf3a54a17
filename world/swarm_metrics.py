"""The field's swarm metrics, computed one way for every law: safety, order, union, connectivity.

Rules:
1. Pure numpy and scipy (cKDTree, csgraph, eigvalsh): no clock, no RNG, no I/O. Inputs are
   world-frame positions and velocities of any run, whoever produced it (``tfa sim``,
   ``tfa spawn``, any baseline law), so every law is measured by the same code.
2. Rows with a non-finite coordinate (a robot absent from a frame) are left out of that frame.
3. The definitions, per frame (n robots present, P = n(n−1)/2 pairs):

   * **Collisions** (bodies of radius r): a pair collides while its distance is < 2·r.
     ``collision_count`` counts onsets (a pair colliding in a frame where it did not in the
     frame before, or in the first frame); ``collision_time`` is the time, s, during which at
     least one pair collides (each colliding frame k ≥ 1 counts t_k − t_{k−1}). Points
     (r = 0) never collide.
   * **Safety** (SwarmLab, Soria et al. 2021, ``compute_swarm_performance.m``): 1 − (colliding
     pairs)/P; 1 with fewer than two robots. The mean over a run hides a single crash, so the
     report prints the **minimum pair distance** beside it.
   * **Neighbourhood graph** for order, union and connectivity: i–j linked when
     |p_i − p_j| ≤ ``link`` (the report passes SR, what a robot senses; SwarmLab's r).
   * **Order** (SwarmLab): the mean over robots of the mean, over its linked neighbours, of
     cos(angle between their velocities); a robot without neighbours counts 1, as in SwarmLab.
     A pair in which either robot is at rest has no angle and is left out; a frame with no
     moving pair at all is NaN (a swarm at rest has no order to measure).
   * **Union** (SwarmLab): (n − components)/(n − 1) of the graph: 1 when connected, 0 when
     every robot is alone; 1 for a single robot.
   * **Algebraic connectivity** (SwarmLab): λ₂ of the graph Laplacian L = D − A, divided by n;
     0 when disconnected. Computed for n ≤ ``MAX_EIG`` (a dense eigenproblem), NaN above.
   * **Deviation energy** (Olfati-Saber 2006, "Flocking for multi-agent dynamic systems:
     algorithms and theory", Eq. 7): E = Σ_i Σ_{j ∈ N_i} (|p_j − p_i| − d)² / (|ℰ| + 1), with
     N_i the robots within κ·d (κ = 1.2, his examples) and |ℰ| the number of such edges;
     reported normalised, E/d² (unitless; 0 for a perfect lattice at d = d_u).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from world.metrics import min_pairwise_distance

#: Largest swarm whose algebraic connectivity is computed (a dense n×n eigenproblem).
MAX_EIG = 1500
#: Olfati-Saber's interaction range, in units of d.
KAPPA = 1.2


@dataclass(frozen=True)
class SwarmCurves:
    """The metrics of every frame of a run, each of shape ``(T,)`` (module docstring).

    Attributes:
        times: s.
        colliding: Pairs closer than 2·radius.
        safety: SwarmLab's safety, in [0, 1].
        min_distance: Closest pair, units (inf with fewer than two robots).
        order: SwarmLab's order, in [−1, 1] (NaN with no moving pair).
        union: SwarmLab's union, in [0, 1].
        connectivity: λ₂/n (NaN above ``MAX_EIG`` robots).
        deviation_energy: Olfati-Saber's E/d², unitless.
    """

    times: NDArray[np.float64]
    colliding: NDArray[np.int64]
    safety: NDArray[np.float64]
    min_distance: NDArray[np.float64]
    order: NDArray[np.float64]
    union: NDArray[np.float64]
    connectivity: NDArray[np.float64]
    deviation_energy: NDArray[np.float64]


def _pairs(pos: NDArray[np.float64], reach: float, *, strict: bool) -> NDArray[np.intp]:
    """Pairs (i < j) within ``reach`` (``strict``: closer than), shape ``(E, 2)``."""
    if len(pos) < 2 or reach <= 0.0:
        return np.zeros((0, 2), dtype=np.intp)
    pairs = cKDTree(pos).query_pairs(reach, output_type="ndarray").reshape(-1, 2)
    if strict and len(pairs):
        gap = pos[pairs[:, 0]] - pos[pairs[:, 1]]
        pairs = pairs[np.sqrt((gap * gap).sum(axis=1)) < reach]
    out: NDArray[np.intp] = np.asarray(pairs, dtype=np.intp)
    return out


def order(velocities: ArrayLike, links: ArrayLike) -> float:
    """SwarmLab's order of one frame (module docstring).

    Args:
        velocities: Shape ``(n, 2)``, units/s.
        links: Shape ``(E, 2)``, the neighbourhood graph's pairs.
    """
    vel = np.asarray(velocities, dtype=np.float64).reshape(-1, 2)
    edges = np.asarray(links, dtype=np.intp).reshape(-1, 2)
    n = len(vel)
    speed = np.sqrt((vel * vel).sum(axis=1))
    both = np.concatenate([edges, edges[:, ::-1]])                # each robot's neighbours
    moving = (speed[both[:, 0]] > 0) & (speed[both[:, 1]] > 0)
    if not moving.any():
        return float("nan")
    both = both[moving]
    cos = (vel[both[:, 0]] * vel[both[:, 1]]).sum(axis=1) / (speed[both[:, 0]]
                                                            * speed[both[:, 1]])
    total = np.bincount(both[:, 0], weights=cos, minlength=n)
    count = np.bincount(both[:, 0], minlength=n)
    per_robot = np.where(count > 0, total / np.maximum(count, 1), 1.0)
    return float(per_robot.mean())


def union_and_connectivity(n: int, links: ArrayLike) -> tuple[float, float]:
    """SwarmLab's union and λ₂/n of the graph with ``n`` nodes and pairs ``links``."""
    edges = np.asarray(links, dtype=np.intp).reshape(-1, 2)
    if n < 2:
        return 1.0, 0.0
    graph = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
    parts, _ = connected_components(graph, directed=False)
    union = (n - parts) / (n - 1)
    if n > MAX_EIG:
        return float(union), float("nan")
    adj = np.zeros((n, n))
    adj[edges[:, 0], edges[:, 1]] = 1.0
    adj[edges[:, 1], edges[:, 0]] = 1.0
    lap = np.diag(adj.sum(axis=1)) - adj
    eig = np.linalg.eigvalsh(lap)
    return float(union), float(max(eig[1], 0.0) / n)


def deviation_energy(positions: ArrayLike, d: float, kappa: float = KAPPA) -> float:
    """Olfati-Saber's deviation energy of one frame, normalised by d² (module docstring)."""
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    pos = pos[np.isfinite(pos).all(axis=1)]
    edges = _pairs(pos, kappa * d, strict=True)
    if not len(edges):
        return 0.0
    gap = pos[edges[:, 0]] - pos[edges[:, 1]]
    err = np.sqrt((gap * gap).sum(axis=1)) - d
    return float(2.0 * (err * err).sum() / (len(edges) + 1) / (d * d))


def swarm_curves(times: ArrayLike, positions: ArrayLike, velocities: ArrayLike | None,
                 radius: float, link: float, d: float) -> SwarmCurves:
    """Every metric at every frame.

    Args:
        times: Shape ``(T,)``, s.
        positions: Shape ``(T, n, 2)``, units (NaN rows: absent).
        velocities: Shape ``(T, n, 2)``, units/s, or None (order is then NaN).
        radius: Body radius, units (0: points).
        link: Neighbourhood radius for order, union and connectivity, units.
        d: The lattice distance of the deviation energy, units (d_u).
    """
    t = np.asarray(times, dtype=np.float64).reshape(-1)
    pos_all = np.asarray(positions, dtype=np.float64).reshape(len(t), -1, 2)
    vel_all = None if velocities is None else np.asarray(velocities, dtype=np.float64).reshape(
        pos_all.shape)
    cols: dict[str, list[float]] = {k: [] for k in ("safety", "min_distance", "order", "union",
                                                    "connectivity", "deviation_energy")}
    colliding = []
    for k in range(len(t)):
        here = np.isfinite(pos_all[k]).all(axis=1)
        pos = pos_all[k][here]
        n = len(pos)
        hits = len(_pairs(pos, 2.0 * radius, strict=True))
        colliding.append(hits)
        cols["safety"].append(1.0 - hits / (n * (n - 1) / 2) if n >= 2 else 1.0)
        cols["min_distance"].append(min_pairwise_distance(pos))
        links = _pairs(pos, link, strict=False)
        vel = None if vel_all is None else vel_all[k][here]
        cols["order"].append(float("nan") if vel is None else order(vel, links))
        union, conn = union_and_connectivity(n, links)
        cols["union"].append(union)
        cols["connectivity"].append(conn)
        cols["deviation_energy"].append(deviation_energy(pos, d))
    arrays = {k: np.asarray(v, dtype=np.float64) for k, v in cols.items()}
    return SwarmCurves(times=t, colliding=np.asarray(colliding, dtype=np.int64), **arrays)


def collisions(times: ArrayLike, positions: ArrayLike, radius: float) -> tuple[int, float]:
    """``(collision_count, collision_time)`` of a run (module docstring).

    Args:
        times: Shape ``(T,)``, s.
        positions: Shape ``(T, n, 2)``, units; robots matched by row across frames.
        radius: Body radius, units; 0 gives ``(0, 0.0)``.
    """
    t = np.asarray(times, dtype=np.float64).reshape(-1)
    pos_all = np.asarray(positions, dtype=np.float64).reshape(len(t), -1, 2)
    count, seconds = 0, 0.0
    before: set[tuple[int, int]] = set()
    for k in range(len(t)):
        rows = np.flatnonzero(np.isfinite(pos_all[k]).all(axis=1))
        pairs = _pairs(pos_all[k][rows], 2.0 * radius, strict=True)
        now = {(int(rows[a]), int(rows[b])) for a, b in pairs}
        count += len(now - before)
        if now and k >= 1:
            seconds += float(t[k] - t[k - 1])
        before = now
    return count, seconds


def _finite_mean(x: NDArray[np.float64]) -> float | None:
    x = x[np.isfinite(x)]
    return float(x.mean()) if x.size else None


def _finite_min(x: NDArray[np.float64]) -> float | None:
    x = x[np.isfinite(x)]
    return float(x.min()) if x.size else None


def summary(curves: SwarmCurves, count: int, seconds: float) -> dict[str, float | int | None]:
    """The JSON-ready figures of a run: collisions, and each curve's mean, minimum or end."""
    return {
        "collisions": count, "collision_time_s": seconds,
        "safety_mean": _finite_mean(curves.safety), "safety_min": _finite_min(curves.safety),
        "min_pair_distance": _finite_min(curves.min_distance),
        "order_mean": _finite_mean(curves.order),
        "union_final": float(curves.union[-1]), "union_min": _finite_min(curves.union),
        "connectivity_final": (None if not np.isfinite(curves.connectivity[-1])
                               else float(curves.connectivity[-1])),
        "connectivity_min": _finite_min(curves.connectivity),
        "deviation_energy_final": float(curves.deviation_energy[-1]),
    }
