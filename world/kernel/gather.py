"""A new neighbour list: the robots within a radius of one robot, nearest first, from the
cell list of ``world.kernel.scan``.

Rules:
1. ``gather`` lists the robots within a radius of a robot from the cell list, nearest first:
   the neighbour lists of ``world.kernel.lists`` (its rule 1), which decides robots with
   ``select`` where their lists cannot. It writes every robot of the cells it scans into
   scratch space and keeps those within the radius by a count (no branch), then places each
   by its rank in the order (squared distance, scan order), counted with comparisons only:
   the same list, ties in the same order, as inserting them one by one, whose branches
   mispredict. At N = 1e5, one thread, both versions run at once: a new list cost 0.87 µs
   with insertion, 0.70 with ranks. A crowd that outgrows the scratch space is gathered by
   insertion (``gather_sorted``).
2. Each listed robot's distance is kept as a float32 lower bound (``bound``), for the
   list scan's stops (``world.kernel.lists`` rule 6).
3. Plain loops; no clock, no RNG, no I/O; a call writes only its outputs and scratch space.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from agents.kernel.jit import jit
from world.kernel.scan import RING_SLACK, cell, gap

#: Below this (units) a kept distance is stored as 0: float32's normal range starts at 1.2e-38.
FLOAT32_NORMAL = 1e-37
#: The scratch space ``gather`` is given by its callers, robots (rule 1).
GATHER = 128


def _bound(key: float) -> np.float32:
    """A lower bound of the length whose square is ``key`` (rule 2): rounded
    down, never above 1e38 (float32); never decreasing in ``key``."""
    low = math.sqrt(key) * (1.0 - 1e-6)
    # float32 rounds to nearest: within 6e-8 of a normal value, far inside the 1e-6 taken
    # off; below its normal range (1.2e-38) it may round up by half of 1.4e-45, so 0 there
    return np.float32(min(low, 1e38)) if low >= FLOAT32_NORMAL else np.float32(0.0)


bound = jit(_bound, inline=True)


def _lower_bounds(keys: NDArray[np.float64], count: int, dist: NDArray[np.float32]) -> None:
    """Writes into ``dist[:count]`` ``bound`` of each squared length in ``keys``."""
    for t in range(count):
        dist[t] = bound(keys[t])


lower_bounds = jit(_lower_bounds, inline=True)


def _gather_sorted(slot: int, xi: float, yi: float, ti: float, tj: float, reach: float,
                   start: NDArray[np.int64], order: NDArray[np.int64], sx: NDArray[np.float64],
                   sy: NDArray[np.float64], nx: int, ny: int, h: float, inv: float,
                   slack: float, out: NDArray[np.int32], dist: NDArray[np.float32],
                   keys: NDArray[np.float64]) -> tuple[int, float]:
    """``gather``'s result by insertion into ``out`` (rule 1), for crowds that outgrow its
    scratch space; ``keys`` holds at least ``out``'s length."""
    cap = out.shape[0]
    r2 = reach * reach
    lim = ((reach + slack) * inv / (1.0 - RING_SLACK)) ** 2 * (1.0 + 1e-9)
    span = math.sqrt(lim)
    count = 0
    left = math.inf  # the least squared distance left out for want of room
    for b in range(max(cell(tj - span, ny - 1), 0), cell(tj + span, ny - 1) + 1):
        gb = gap(tj, b)
        rest = lim - gb * gb
        if rest < 0.0:
            continue
        w = math.sqrt(rest) * (1.0 + 1e-9)
        a0 = max(cell(ti - w, nx - 1), 0)
        a1 = cell(ti + w, nx - 1)
        if a0 <= a1:
            row = b * nx
            for k in range(start[row + a0], start[row + a1 + 1]):
                rx = sx[k] - xi
                ry = sy[k] - yi
                sq = rx * rx + ry * ry
                if sq > r2 or k == slot:
                    continue
                if count == cap:  # full: the farthest of the list and this one, one is out
                    if sq >= keys[cap - 1]:
                        left = min(left, sq)
                        continue
                    left = min(left, keys[cap - 1])
                    count -= 1
                at = count
                while at > 0 and keys[at - 1] > sq:
                    keys[at] = keys[at - 1]
                    out[at] = out[at - 1]
                    at -= 1
                keys[at] = sq
                out[at] = order[k]
                count += 1
    lower_bounds(keys, count, dist)
    if left < math.inf:
        reach = min(reach, math.sqrt(left) * (1.0 - 1e-6))
    return count, reach


gather_sorted = jit(_gather_sorted, inline=True)


def _gather(slot: int, xi: float, yi: float, ti: float, tj: float, reach: float,
            start: NDArray[np.int64], order: NDArray[np.int64], sx: NDArray[np.float64],
            sy: NDArray[np.float64], nx: int, ny: int, h: float, inv: float, slack: float,
            out: NDArray[np.int32], dist: NDArray[np.float32], keys: NDArray[np.float64],
            ids: NDArray[np.int64]) -> tuple[int, float]:
    """Writes into ``out`` the entries of ``order`` (list slots) of the robots but the one in
    sorted slot ``slot`` whose squared distance to ``(xi, yi)`` is at most ``reach``² (rule 1).

    They are sorted by that squared distance, ties in scan order, and ``dist`` gets a lower
    bound of each one's distance (rule 2). ``keys`` and ``ids`` are scratch space of one
    length; a crowd that outgrows it is gathered by ``gather_sorted``, with the same result.

    When more than fit, the nearest ones are kept and the radius shrinks to below the
    nearest one left out.

    Returns:
        ``(count, radius)``: how many were written, and a radius (units) such that every
        robot left out is farther (rule 1).
    """
    cap = out.shape[0]
    room = keys.shape[0]
    r2 = reach * reach
    # Squared radius, in cells, of the disc whose cells can hold a robot within reach.
    lim = ((reach + slack) * inv / (1.0 - RING_SLACK)) ** 2 * (1.0 + 1e-9)
    span = math.sqrt(lim)
    count = 0
    for b in range(max(cell(tj - span, ny - 1), 0), cell(tj + span, ny - 1) + 1):
        gb = gap(tj, b)
        rest = lim - gb * gb
        if rest < 0.0:
            continue
        w = math.sqrt(rest) * (1.0 + 1e-9)  # the row's cells within the disc, one range
        a0 = max(cell(ti - w, nx - 1), 0)
        a1 = cell(ti + w, nx - 1)
        if a0 <= a1:
            row = b * nx
            lo = start[row + a0]
            hi = start[row + a1 + 1]
            if count + hi - lo > room:
                return gather_sorted(slot, xi, yi, ti, tj, reach, start, order, sx, sy, nx,
                                     ny, h, inv, slack, out, dist, keys)
            # Written always, kept by the count: no branch. Positions are finite, so a
            # squared length is never NaN (it may be inf), and <= is the negation of >.
            for k in range(lo, hi):
                rx = sx[k] - xi
                ry = sy[k] - yi
                sq = rx * rx + ry * ry
                keys[count] = sq
                ids[count] = k
                count += (sq <= r2) & (k != slot)
    left = math.inf  # the least squared distance left out for want of room
    for t in range(count):  # rank = place in the order (key, scan order): no branch
        key = keys[t]
        rank = 0
        for u in range(t):
            rank += keys[u] <= key
        for u in range(t + 1, count):
            rank += keys[u] < key
        if rank < cap:
            out[rank] = order[ids[t]]
            dist[rank] = bound(key)
        elif rank == cap:
            left = key
    if left < math.inf:
        reach = min(reach, math.sqrt(left) * (1.0 - 1e-6))
    return min(count, cap), reach


gather = jit(_gather, inline=True)
