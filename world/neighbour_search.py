"""Exact, SR-limited neighbour selection at scale, reusing one K-nearest query across ticks.

Rules:
1. Pure: numpy and scipy's cKDTree only; no clock (the caller may hand one in for the benchmark),
   no RNG, no I/O. It owns *which robots a robot's law sees*; the law itself is the caller's
   ``decide`` callable (``agents.controller.decide_batch``), which it never re-implements.
2. The cache. Every few ticks, ``NeighbourCache`` asks a KD-tree for each robot's K nearest
   robots (K = 24, or 48) within SR + skin, nearest first. Scanning a robot's first c columns,
   ``cut0`` bounds every robot left out of them: column c−1's distance, SR + skin where the
   query ran out, inf when nobody was left out. Robots have moved by ``disp`` since (``dmax``
   the largest), so a robot left out is now at least ``cut = cut0_i − disp_i − dmax`` away.
   A rebuild comes once ``dmax`` > skin, or once many robots fail rule 3.
3. Exactness. Among the scanned robots within SR (flocking: within SA_d) robot i's pair
   (s1, s2) is found by the paper's rule (nearest; then least |p_j| + |p_j − p_s1|). It is the
   pair over the *full* SR set when ``cut > SR`` (nobody within SR is missing) or when the best
   path found is < ``cut`` (a missing robot's path is >= its distance >= cut): the certificate
   of ``agents.neighbours.prune_certified``. Fewer than two candidates need ``cut > SR``.
   Robots that fail are scanned again on more columns (levels, e.g. 24 then 48).
4. The law decides on what was selected: certified robots give ``decide`` just their pair (two
   columns, nearest first), and ``decide`` selects among them exactly as it would among all.
   A robot whose nearest or best path is tied within 1e-9 (relative) among its scanned robots,
   or that no level certifies, is decided on its full SR set instead (K-nearest queries of the
   cached tree within SR + dmax, K doubled until they run out, filtered to SR, in increasing
   robot index as ``world.sensing`` lists them), so the law's own tie-breaking settles it.
5. Membership is ``world.sensing.candidates`` (the SR rule, inclusive) and, in flocking, the
   law's ``agents.controller.half_disc``, on the very vectors the law receives.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from agents.controller import Decision, half_disc
from agents.neighbours import pair_costs, prune_certified
from world.sensing import candidates

#: Relative slack for ties and certificates: far above rounding (1e-16), far below geometry.
EPS = 1e-9
#: Rows scanned per block: small enough that a block's temporaries stay in cache.
BLOCK = 4096
#: Cells (robots x K) per fallback query, about 32 MB per float64 array.
CHUNK_CELLS = 1 << 22
#: Below this many query points, threads cost more than they save.
_THREADS_FROM = 4096

#: ``decide(rows, rel, valid) -> Decision`` for robots ``rows`` (r,) whose padded candidates are
#: ``rel`` (r, K, 2), robot frame, with mask ``valid`` (r, K).
DecideFn = Callable[[NDArray[np.intp], NDArray[np.float64], NDArray[np.bool_]], Decision]


@dataclass
class SearchStats:
    """What one ``NeighbourCache.decide`` did, for the benchmark's breakdown.

    Attributes:
        rebuilt: Whether the KD-tree and the K-nearest lists were rebuilt this call.
        fast: Robots decided on their certified cached pair.
        full: Robots decided on their full SR set (ties, or not certified).
        seconds: Wall time by phase: ``index`` (tree build), ``query`` (K-nearest query),
            ``select`` (cached scan and certificates), ``law`` (decide on pairs),
            ``fallback`` (ball queries and decide on full sets).
    """

    rebuilt: bool = False
    fast: int = 0
    full: int = 0
    seconds: dict[str, float] = field(default_factory=dict)


def _no_clock() -> float:
    return 0.0


class NeighbourCache:
    """Reusable K-nearest lists over a swarm (rules 2–4).

    Args:
        sr: Sensing range, units.
        k: Robots kept per list, or a rising tuple of list lengths tried in turn (a robot not
            certified on its nearest k[0] is scanned again on its nearest k[1], ...); the result
            is exact whatever k is, k only trades speed.
        skin: Rebuild once some robot has moved this far since the last build (default SR/8).
        rebuild_fraction: Also rebuild after a call in which more than this fraction of the
            robots (or twice the fraction right after the last build, if larger) needed their
            full SR set.
    """

    def __init__(self, sr: float, k: int | tuple[int, ...] = 24, skin: float | None = None,
                 rebuild_fraction: float = 0.05) -> None:
        self.sr = float(sr)
        self.levels = tuple(sorted({max(1, int(v)) for v in ((k,) if isinstance(k, int) else k)}))
        self.k = self.levels[-1]
        self.skin = float(sr) / 8.0 if skin is None else float(skin)
        self.rebuild_fraction = float(rebuild_fraction)
        self.tree: cKDTree | None = None
        self._ref = np.zeros((0, 2))
        self._cand = np.zeros((0, 0), dtype=np.intp)
        self._cuts: list[NDArray[np.float64]] = []
        self._cols: list[int] = []
        self._stale = True
        self._fresh_fraction = 0.0

    def _rebuild(self, pos: NDArray[np.float64], clock: Callable[[], float],
                 seconds: dict[str, float]) -> None:
        n = len(pos)
        t0 = clock()
        self.tree = cKDTree(pos)
        t1 = clock()
        kq = min(self.k + 1, n)
        reach = self.sr + self.skin
        dist, idx = self.tree.query(pos, k=kq, distance_upper_bound=reach * (1.0 + EPS),
                                    workers=-1 if n >= _THREADS_FROM else 1)
        dist = np.asarray(dist, dtype=np.float64).reshape(n, kq)
        idx = np.asarray(idx, dtype=np.intp).reshape(n, kq)
        # Level L scans the first c_L columns (nearest first). A robot left out of them is at
        # least as far as column c_L - 1; beyond reach if that column ran out (inf); and nobody
        # is left out when every robot was returned.
        self._cols, self._cuts = [], []
        for level in self.levels:
            c = min(level + 1, kq)
            last = dist[:, c - 1]
            self._cols.append(c)
            self._cuts.append(np.where(np.isinf(last), reach, np.inf if c >= n else last))
        # Padding (n from the tree) becomes the robot itself, which the scan drops like self.
        idx = np.where(idx < n, idx, np.arange(n)[:, None])
        self._cand = idx.astype(np.int32 if n < 2**31 else np.intp)
        self._ref = pos.copy()
        self._stale = False
        seconds["index"] = seconds.get("index", 0.0) + t1 - t0
        seconds["query"] = seconds.get("query", 0.0) + clock() - t1

    def decide(self, positions: NDArray[np.float64], rows: NDArray[np.intp], decide: DecideFn,
               ahead: NDArray[np.float64] | None = None, *,
               clock: Callable[[], float] | None = None,
               stats: SearchStats | None = None) -> tuple[Decision, NDArray[np.intp],
                                                          NDArray[np.intp]]:
        """Runs ``decide`` for ``rows`` on exactly selected neighbours.

        Args:
            positions: Shape ``(n, 2)``, world frame, units.
            rows: Shape ``(r,)``, the robots that decide now.
            decide: The law on padded candidates (``DecideFn``).
            ahead: Shape ``(n, 2)``, unit flocking direction of every robot (SA_d is
                ``p · u > 0``, as in ``decide_batch``), or None in aggregation.
            clock: A timer for ``stats.seconds`` (the benchmark's); none by default.
            stats: Filled with what was done, when given.

        Returns:
            ``(decision, s1, s2)`` for ``rows``: the law's decision, and the robot indices of
            s1 and s2, shape ``(r,)``, -1 where s1 is the virtual point or a neighbour is absent.
        """
        tick = clock or _no_clock
        seconds: dict[str, float] = {}
        pos = np.asarray(positions, dtype=np.float64)
        n, r = len(pos), len(rows)
        disp = (np.hypot(*(pos - self._ref).T) if len(self._ref) == n
                else np.zeros(n))
        rebuilt = (self._stale or self.tree is None or len(self._ref) != n
                   or float(disp.max(initial=0.0)) > self.skin)
        if rebuilt:
            self._rebuild(pos, tick, seconds)
            disp = np.zeros(n)
        dmax = float(disp.max(initial=0.0))
        velocity = np.zeros((r, 2))
        goal = np.zeros((r, 2))
        i1 = np.full(r, -1, dtype=np.intp)
        i2 = np.full(r, -1, dtype=np.intp)
        s1 = np.full(r, -1, dtype=np.intp)
        s2 = np.full(r, -1, dtype=np.intp)
        out = (velocity, goal, i1, i2, s1, s2)
        slow_parts = []
        select = law = 0.0
        # Blocks of rows keep every temporary in cache; the result does not depend on BLOCK.
        for lo in range(0, r, BLOCK):
            at = np.arange(lo, min(lo + BLOCK, r))
            for level in range(len(self.levels)):
                t0 = tick()
                fast, pair, ok, table, slow = self._scan(pos, rows[at], level, disp, dmax,
                                                         ahead)
                t1 = tick()
                if fast.size:
                    self._store(decide(rows[at[fast]], pair, ok), table, at[fast], *out)
                at = at[slow]
                select += t1 - t0
                law += tick() - t1
                if not at.size:
                    break
            slow_parts.append(at)
        slow = np.concatenate(slow_parts) if slow_parts else np.zeros(0, dtype=np.intp)
        t2 = tick()
        if slow.size:
            for at, idx, rel, ok in self._full_sets(pos, rows[slow], dmax):
                self._store(decide(rows[slow[at]], rel, ok), idx, slow[at], *out)
        seconds["select"], seconds["law"], seconds["fallback"] = select, law, tick() - t2
        fraction = slow.size / max(r, 1)
        if rebuilt:
            self._fresh_fraction = fraction
        if fraction > max(self.rebuild_fraction, 2.0 * self._fresh_fraction) and slow.size > 8:
            self._stale = True
        if stats is not None:
            stats.rebuilt, stats.fast, stats.full, stats.seconds = (rebuilt, r - int(slow.size),
                                                                    int(slow.size), seconds)
        return Decision(velocity=velocity, goal=goal, i1=i1, i2=i2), s1, s2

    def _scan(self, pos: NDArray[np.float64], rows: NDArray[np.intp],
              level: int, disp: NDArray[np.float64], dmax: float,
              ahead: NDArray[np.float64] | None
              ) -> tuple[NDArray[np.intp], NDArray[np.float64], NDArray[np.bool_],
                         NDArray[np.intp], NDArray[np.intp]]:
        """Rule 3 on the first ``self._cols[level]`` cached robots of each of ``rows``.

        Returns:
            ``(fast, pair, ok, table, slow)``: positions in ``rows`` of the certified robots,
            their pairs (f, 2, 2) nearest first with mask (f, 2) and robot indices (f, 2), and
            the positions in ``rows`` of the robots that need their full SR set.
        """
        r = len(rows)
        cand = self._cand[rows, :self._cols[level]]                  # (r, K), self = padding
        found = candidates(pos, rows, cand, self.sr)
        ok = found.valid if ahead is None else half_disc(found.rel, found.valid, ahead[rows])
        rx, ry = found.rel[..., 0], found.rel[..., 1]
        # The law's own pair rule and its costs (d: inf where not a candidate; tot: the path).
        j1, j2, d, tot = pair_costs(found.rel, ok)
        j1, j2 = np.maximum(j1, 0), np.maximum(j2, 0)                # -1 lanes are masked below
        line = np.arange(r)
        d1 = d[line, j1]
        t2 = tot[line, j2]
        count = ok.sum(axis=1)
        tie = (count >= 1) & ((d <= d1[:, None] * (1.0 + EPS)).sum(axis=1) > 1)
        tie |= (count >= 2) & ((tot <= t2[:, None] * (1.0 + EPS)).sum(axis=1) > 1)
        cut = self._cuts[level][rows] - disp[rows] - dmax
        best = np.where(count >= 2, t2, np.inf)
        good = ((cut > self.sr * (1.0 + EPS)) | prune_certified(best, cut, EPS)) & ~tie
        fast = np.flatnonzero(good)
        a, b = j1[fast], j2[fast]
        pair = np.empty((fast.size, 2, 2))
        pair[:, 0, 0], pair[:, 0, 1] = rx[fast, a], ry[fast, a]
        pair[:, 1, 0], pair[:, 1, 1] = rx[fast, b], ry[fast, b]
        ok = np.stack([count[fast] >= 1, count[fast] >= 2], axis=1)
        table = np.stack([cand[fast, a], cand[fast, b]], axis=1).astype(np.intp)
        return fast, pair, ok, table, np.flatnonzero(~good)

    @staticmethod
    def _store(dec: Decision, table: NDArray[np.intp], at: NDArray[np.intp],
               velocity: NDArray[np.float64], goal: NDArray[np.float64], i1: NDArray[np.intp],
               i2: NDArray[np.intp], s1: NDArray[np.intp], s2: NDArray[np.intp]) -> None:
        velocity[at] = dec.velocity
        goal[at] = dec.goal
        i1[at], i2[at] = dec.i1, dec.i2
        s1[at] = _robot_of(table, dec.i1)
        s2[at] = _robot_of(table, dec.i2)

    def _full_sets(self, pos: NDArray[np.float64], rows: NDArray[np.intp], dmax: float
                   ) -> Iterator[tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.float64],
                                       NDArray[np.bool_]]]:
        """Every robot within SR of each of ``rows`` (rule 4), in increasing index.

        The cached tree holds the positions of the last build; a robot within SR now was within
        SR + dmax of the querying robot's current position there. We ask it for the K nearest
        within that radius, doubling K for the robots whose query did not run out. Queries go
        in chunks of about ``CHUNK_CELLS`` cells, so even a swarm where everyone senses
        everyone stays within memory.

        Yields:
            Groups ``(at, idx, rel, ok)``: positions in ``rows``, robot indices (padding n),
            relative positions and mask.
        """
        assert self.tree is not None
        n = len(pos)
        pending = np.arange(len(rows))
        k = 2 * self.k + 1
        while pending.size:
            kq = min(k, n)
            step = max(1, CHUNK_CELLS // kq)
            later = []
            for lo in range(0, pending.size, step):
                part = pending[lo:lo + step]
                who = rows[part]
                dist, idx = self.tree.query(pos[who], k=kq,
                                            distance_upper_bound=(self.sr + dmax) * (1.0 + EPS),
                                            workers=-1 if len(who) >= _THREADS_FROM else 1)
                dist = np.asarray(dist).reshape(len(who), kq)
                idx = np.asarray(idx, dtype=np.intp).reshape(len(who), kq)
                done = np.isinf(dist[:, -1]) | (kq >= n)
                later.append(part[~done])
                if not done.any():
                    continue
                idx = np.sort(idx[done], axis=1)  # increasing index; padding (n) last
                width = max(1, int((idx < n).sum(axis=1).max()))
                idx = idx[:, :width]
                found = candidates(pos, who[done], idx, self.sr)
                yield part[done], idx, found.rel, found.valid
            pending = np.concatenate(later)
            k *= 2


def _robot_of(idx: NDArray[np.intp], col: NDArray[np.intp]) -> NDArray[np.intp]:
    """Robot index at column ``col`` of each row of ``idx``; -1 where ``col`` < 0."""
    picked = np.take_along_axis(idx, np.maximum(col, 0)[:, None], axis=1)[:, 0]
    return np.where(col >= 0, picked, -1)
