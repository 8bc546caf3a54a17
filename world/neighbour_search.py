"""Exact, SR-limited candidate sets for the batch law, from a KD-tree's K-nearest query.

Rules:
1. Pure: numpy and scipy's cKDTree only; no clock, no RNG, no I/O. It owns *which robots a
   robot's law sees*; it must not know the law (the caller passes a ``decide`` callable).
2. Exactness. ``decide_batch`` takes padded candidates; we give each robot its K nearest robots
   within SR (K small, e.g. 8) and keep the decision only when it is *certified*: no robot left
   out of the K could have changed it. A left-out robot is at least as far as the farthest
   returned one (``cut``), so its path length |p_j| + |p_j − p_s1| is >= cut; if the best path
   found (``agents.neighbours.pair_total``) is < cut, the selection is the one over the full SR
   set (``agents.neighbours.prune_certified``). Robots with fewer than two candidates in the
   selection set (aggregation: SA; flocking: SA_d) are certified only when nobody was left out.
   Uncertified robots are redone with K doubled, only them, until every robot is certified.
3. Candidates are listed in increasing robot index (as ``world.sensing`` lists them), so ties
   break toward the lowest index exactly as ``agents.neighbours.select_pair`` does.
4. Membership is ``hypot(p_j − p_i) <= SR`` on the same relative vectors the law receives, the
   inclusive rule of ``world.sensing``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from agents.controller import Decision
from agents.neighbours import pair_total, prune_certified

#: Relative slack on the tree's distances (computed differently from ``np.hypot``), so that
#: rounding can never certify a selection a left-out robot could tie.
_SLACK = 1e-12
#: Below this many query points, threads cost more than they save.
_THREADS_FROM = 4096

#: ``decide(rows, rel, valid) -> Decision`` for the robots ``rows`` (shape (r,)) whose padded
#: candidates are ``rel`` (r, K, 2) with mask ``valid`` (r, K).
DecideFn = Callable[[NDArray[np.intp], NDArray[np.float64], NDArray[np.bool_]], Decision]


@dataclass
class SearchStats:
    """Counters of one search, for the benchmark's breakdown.

    Attributes:
        rounds: Number of K-nearest rounds (1 when every robot was certified at the first K).
        redone: Robot decisions redone with a larger K (summed over rounds after the first).
        k_max: The largest K used.
        seconds: Wall time per phase: ``"query"``, ``"law"`` (decide + certification),
            ``"fallback"`` (every round after the first, query and law together).
    """

    rounds: int = 0
    redone: int = 0
    k_max: int = 0
    seconds: dict[str, float] | None = None


def knn_candidates(tree: cKDTree, positions: NDArray[np.float64], rows: NDArray[np.intp],
                   sr: float, k: int) -> tuple[NDArray[np.intp], NDArray[np.float64],
                                               NDArray[np.bool_], NDArray[np.float64]]:
    """The K nearest robots within SR of each robot in ``rows``, in increasing robot index.

    Args:
        tree: KD-tree over ``positions``.
        positions: Shape ``(n, 2)``, world frame, units.
        rows: Shape ``(r,)``, the querying robots.
        sr: Sensing range, units.
        k: How many neighbours to ask for (self is asked for on top).

    Returns:
        ``(idx, rel, valid, cut)``: ``idx`` shape ``(r, k')`` robot indices (``n`` for padding),
        ``rel`` shape ``(r, k', 2)`` relative positions (robot frame), ``valid`` shape ``(r, k')``
        bool (in SR, not self, not padding), ``cut`` shape ``(r,)``: every robot not in ``idx``
        is at least this far (inf when nobody within SR was left out).
    """
    n = len(positions)
    kq = min(k + 1, n)
    workers = -1 if len(rows) >= _THREADS_FROM else 1
    me = positions[rows]
    dist, idx = tree.query(me, k=kq, distance_upper_bound=sr * (1.0 + 1e-9), workers=workers)
    dist = np.asarray(dist, dtype=np.float64).reshape(len(rows), kq)
    idx = np.asarray(idx, dtype=np.intp).reshape(len(rows), kq)
    # Nobody left out when the query returned everyone, or ran out of robots within SR (inf).
    cut = np.full(len(rows), np.inf) if kq >= n else dist[:, -1] * (1.0 - _SLACK)
    idx = np.sort(idx, axis=1)              # robot-index order; padding (== n) goes last
    present = idx < n
    rel = positions[np.where(present, idx, 0)] - me[:, None, :]
    valid = present & (idx != rows[:, None]) & (np.hypot(rel[..., 0], rel[..., 1]) <= sr)
    return idx, rel, valid, cut


def _robot_of(idx: NDArray[np.intp], col: NDArray[np.intp]) -> NDArray[np.intp]:
    """Robot index at column ``col`` of each row of ``idx``; -1 where ``col`` < 0."""
    picked = np.take_along_axis(idx, np.maximum(col, 0)[:, None], axis=1)[:, 0]
    return np.where(col >= 0, picked, -1)


def exact_decisions(positions: NDArray[np.float64], rows: NDArray[np.intp], sr: float,
                    decide: DecideFn, *, k0: int = 8, tree: cKDTree | None = None,
                    stats: SearchStats | None = None, clock: Callable[[], float] | None = None
                    ) -> tuple[Decision, NDArray[np.intp], NDArray[np.intp]]:
    """Runs ``decide`` for ``rows`` on exact SR-limited candidate sets (rule 2).

    Args:
        positions: Shape ``(n, 2)``, world frame, units.
        rows: Shape ``(r,)``, the robots that decide.
        sr: Sensing range, units.
        decide: The law on padded candidates (see ``DecideFn``).
        k0: The first K.
        tree: A KD-tree over ``positions`` (built here when None).
        stats: Filled with counters when given.
        clock: A timer (e.g. ``time.perf_counter``) for ``stats.seconds``; the caller's, as this
            module reads no clock itself.

    Returns:
        ``(decision, s1, s2)``: the decision of every row (``i1``/``i2`` as the law gave them,
        indices into the final candidate list), and the robot indices of s1 and s2, shape
        ``(r,)``, -1 where virtual or absent.
    """
    r = len(rows)
    velocity = np.zeros((r, 2))
    goal = np.zeros((r, 2))
    i1_out = np.full(r, -1, dtype=np.intp)
    i2_out = np.full(r, -1, dtype=np.intp)
    s1_out = np.full(r, -1, dtype=np.intp)
    s2_out = np.full(r, -1, dtype=np.intp)
    if tree is None:
        tree = cKDTree(positions)
    pending = np.arange(r)
    k = max(1, int(k0))
    tick = clock or (lambda: 0.0)
    seconds = {"query": 0.0, "law": 0.0, "fallback": 0.0}
    rounds = redone = 0
    while pending.size:
        t0 = tick()
        idx, rel, valid, cut = knn_candidates(tree, positions, rows[pending], sr, k)
        t1 = tick()
        dec = decide(rows[pending], rel, valid)
        total = np.where(dec.i1 >= 0, pair_total(rel, dec.i1, dec.i2), np.inf)
        ok = prune_certified(total, cut)
        done = pending[ok]
        velocity[done] = dec.velocity[ok]
        goal[done] = dec.goal[ok]
        i1, i2 = dec.i1[ok], dec.i2[ok]
        i1_out[done], i2_out[done] = i1, i2
        s1_out[done] = _robot_of(idx[ok], i1)
        s2_out[done] = _robot_of(idx[ok], i2)
        t2 = tick()
        if rounds == 0:
            seconds["query"] += t1 - t0
            seconds["law"] += t2 - t1
        else:
            seconds["fallback"] += t2 - t0
            redone += len(pending)
        rounds += 1
        pending = pending[~ok]
        if pending.size:
            k *= 2
    if stats is not None:
        stats.rounds, stats.redone, stats.k_max, stats.seconds = rounds, redone, k, seconds
    return Decision(velocity=velocity, goal=goal, i1=i1_out, i2=i2_out), s1_out, s2_out
