"""Compiled SR-limited neighbour scans feeding the compiled law (``agents.kernel.law``).

Rules:
1. The cell list. ``build_grid`` sorts the robots into square cells of side h (a counting
   sort, O(n + cells)); cells of one row are contiguous in the sorted order, so a row of cells
   is one range. h is a speed knob: any h gives the same result.
2. Rings. ``select`` scans a robot's own cell, then the ring of cells around it, then the
   next ring, and so on. After ring ρ every robot not yet scanned is at least
   ``B = ρ·h·(1 − RING_SLACK)`` away. The scan stops once B > SR (the whole SR set is seen), or
   once at least two candidates are seen and B exceeds both the nearest distance and the best
   path length |p_s2| + |p_s2 − p_s1| (a robot left out has both at least B, so it can neither
   be s1 nor s2, nor tie with them). The selection is then the one over the full SR set.
   Every bound subtracts ``slack``: the rounding of cell indices and, when the cell list is
   older than the positions scanned, how far any robot may have moved from its cell since.
3. Membership is ``world.sensing.candidates``' rule on the same floats: p_j − p_i, inclusive
   ``norm <= SR`` (a squared-length test with slack only skips what is surely outside), self
   excluded by index, coincident robots included; in flocking, SA_d is ``half_disc``'s
   ``p·u > 0`` with u = ``agents.vec.unit(target − p_i)``.
4. Selection breaks ties by the lowest robot index (``law.pick``), so the order in which cells
   are scanned never changes a result; each robot is decided by one thread, so neither does
   the thread count.
5. New lists come from ``world.kernel.gather`` (nearest first, within a radius, from this
   cell list).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from agents.kernel.jit import jit
from agents.kernel.law import goal, norm, pick, second, wins

#: Robots per unit of parallel work; a result never depends on it.
CHUNK = 512
#: Candidate buffer a work unit starts with; a robot that sees more gets larger ones.
BUFFER = 64
#: Relative slack of rule 2's bound, far above the rounding of cell indices (~1e-12).
RING_SLACK = 1e-6
#: Threads are woken only from this many deciding robots: below it, the launch (and, on a busy
#: machine, waiting for a descheduled thread) costs more than the work.
PARALLEL_FROM = 4096


def _build_grid(px: NDArray[np.float64], py: NDArray[np.float64], x0: float, y0: float,
                inv: float, nx: int, ny: int
                ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64],
                           NDArray[np.int64]]:
    """Sorts robots into cells (rule 1).

    Returns:
        ``(cx, cy, start, order)``: each robot's cell column and row, shape ``(n,)``; the
        first sorted slot of each cell, shape ``(nx·ny + 1,)``; robot indices in cell order
        (increasing index within a cell), shape ``(n,)``.
    """
    n = px.shape[0]
    cx = np.empty(n, np.int64)
    cy = np.empty(n, np.int64)
    start = np.zeros(nx * ny + 1, np.int64)
    for i in range(n):
        a = int((px[i] - x0) * inv)
        b = int((py[i] - y0) * inv)
        a = min(max(a, 0), nx - 1)
        b = min(max(b, 0), ny - 1)
        cx[i] = a
        cy[i] = b
        start[b * nx + a + 1] += 1
    for c in range(nx * ny):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    order = np.empty(n, np.int64)
    for i in range(n):
        c = cy[i] * nx + cx[i]
        order[fill[c]] = i
        fill[c] += 1
    return cx, cy, start, order


build_grid = jit(_build_grid)


def _cells(i: int, xi: float, yi: float, lo: int, hi: int, order: NDArray[np.int64],
           sx: NDArray[np.float64], sy: NDArray[np.float64], sr: float, sr2: float,
           flock: bool, ux: float, uy: float, bx: NDArray[np.float64],
           by: NDArray[np.float64], bd: NDArray[np.float64], bj: NDArray[np.int64],
           count: int) -> int:
    """Appends the candidates (rule 3) of the robot in sorted slot ``i`` among the sorted
    slots ``lo..hi-1``; ``bj`` gets their robot indices.

    Returns:
        The new count; entries past the buffers' length are counted, not written.
    """
    cap = bx.shape[0]
    for k in range(lo, hi):
        rx = sx[k] - xi
        ry = sy[k] - yi
        if rx * rx + ry * ry > sr2:
            continue
        if k == i:  # the robot itself (by slot, so a robot on the same spot is still seen)
            continue
        d = norm(rx, ry)
        if not d <= sr:
            continue
        if flock and not rx * ux + ry * uy > 0.0:
            continue
        if count < cap:
            bx[count] = rx
            by[count] = ry
            bd[count] = d
            bj[count] = order[k]
        count += 1
    return count


cells = jit(_cells, inline=True)


def _ring(i: int, xi: float, yi: float, rho: int, ca: int, cb: int, start: NDArray[np.int64],
          order: NDArray[np.int64], sx: NDArray[np.float64], sy: NDArray[np.float64], nx: int,
          ny: int, sr: float, sr2: float, flock: bool, ux: float, uy: float,
          bx: NDArray[np.float64], by: NDArray[np.float64], bd: NDArray[np.float64],
          bj: NDArray[np.int64], count: int) -> int:
    """Appends the candidates in the cells at Chebyshev distance ``rho`` from cell (ca, cb)."""
    a0 = max(ca - rho, 0)
    a1 = min(ca + rho, nx - 1)
    for b in range(max(cb - rho, 0), min(cb + rho, ny - 1) + 1):
        row = b * nx
        if b == cb - rho or b == cb + rho:  # a full row of the ring
            count = cells(i, xi, yi, start[row + a0], start[row + a1 + 1], order, sx, sy, sr,
                          sr2, flock, ux, uy, bx, by, bd, bj, count)
            continue
        if ca - rho >= 0:
            count = cells(i, xi, yi, start[row + ca - rho], start[row + ca - rho + 1], order,
                          sx, sy, sr, sr2, flock, ux, uy, bx, by, bd, bj, count)
        if ca + rho < nx:
            count = cells(i, xi, yi, start[row + ca + rho], start[row + ca + rho + 1], order,
                          sx, sy, sr, sr2, flock, ux, uy, bx, by, bd, bj, count)
    return count


ring = jit(_ring, inline=True)


def _gap(t: float, a: int) -> float:
    """Distance, in cells, from coordinate ``t`` (cell units) to the cell span [a, a + 1]."""
    if t < a:
        return a - t
    if t > a + 1:
        return t - (a + 1)
    return 0.0


gap = jit(_gap, inline=True)


def _cell(t: float, top: int) -> int:
    """``int(t)`` (toward zero) limited to [-1, top]: a cell index bound from a coordinate in
    cell units that may lie far beyond int64 (a huge slack: far offsets, a tiny SR), where a
    plain ``int`` would wrap."""
    if t >= top:
        return top
    if not t > -1.0:  # also NaN
        return -1
    return int(t)


cell = jit(_cell, inline=True)


def _select(i: int, xi: float, yi: float, ti: float, tj: float, start: NDArray[np.int64],
            order: NDArray[np.int64], sx: NDArray[np.float64], sy: NDArray[np.float64],
            nx: int, ny: int, h: float, inv: float, slack: float, sr: float, flock: bool,
            ux: float, uy: float, bx: NDArray[np.float64], by: NDArray[np.float64],
            bd: NDArray[np.float64], bj: NDArray[np.int64]) -> tuple[int, int, int]:
    """Robot ``i``'s candidates that can matter, into the buffers (rule 2).

    ``ti, tj`` are the robot's coordinates in cell units. Phase 1 scans whole rings until s1
    is proven (or SR is covered); phase 2 scans, within the box of half side min(SR, path
    length found), only the cells whose nearest point to the robot plus nearest point to s1
    does not exceed the best path length found so far: a robot in any other cell is farther
    than SR or has a longer path.

    Returns:
        ``(count, k1, k2)``: how many candidates were counted (written while they fit) and
        ``law.pick``'s slots of s1 and s2 among them.
    """
    cap = bx.shape[0]
    sr2 = sr * sr * (1.0 + 1e-9)  # only skips what is surely beyond SR
    step = h * (1.0 - RING_SLACK)
    ca = min(max(int(ti), 0), nx - 1)
    cb = min(max(int(tj), 0), ny - 1)
    count = 0
    k1 = -1
    rho = 0
    while True:
        before = count
        count = ring(i, xi, yi, rho, ca, cb, start, order, sx, sy, nx, ny, sr, sr2, flock,
                     ux, uy, bx, by, bd, bj, count)
        if count > cap:
            return count, -1, -1
        for k in range(before, count):  # the nearest, lowest index on ties (law.pick)
            if wins(bd[k], bj[k], bd[k1], bj[k1], k1 >= 0):
                k1 = k
        bound = rho * step - slack  # nobody left out is nearer (rule 2)
        if (bound > sr or (ca - rho <= 0 and cb - rho <= 0 and ca + rho >= nx - 1
                           and cb + rho >= ny - 1)):
            k1, k2, total = pick(bx, by, bd, bj, count)
            return count, k1, k2
        if k1 >= 0 and bound > bd[k1]:
            break
        rho += 1
    k1, k2, total = pick(bx, by, bd, bj, count)
    if k2 >= 0 and rho * step - slack > total:
        return count, k1, k2
    s1x = bx[k1]
    s1y = by[k1]
    reach = (min(sr, total) + slack) * inv * (1.0 + RING_SLACK)  # in cells
    s1a = ti + s1x * inv
    s1b = tj + s1y * inv
    for b in range(max(cell(tj - reach, ny - 1), 0), cell(tj + reach, ny - 1) + 1):
        gb = gap(tj, b)
        gs = gap(s1b, b)
        row = b * nx
        inner = abs(b - cb) <= rho
        for a in range(max(cell(ti - reach, nx - 1), 0), cell(ti + reach, nx - 1) + 1):
            if inner and abs(a - ca) <= rho:
                continue  # scanned in phase 1
            ga = gap(ti, a)
            near = math.sqrt(ga * ga + gb * gb) * step - slack
            if near > sr or near > total:
                continue
            gsa = gap(s1a, a)
            if near + math.sqrt(gsa * gsa + gs * gs) * step - slack > total:
                continue
            before = count
            count = cells(i, xi, yi, start[row + a], start[row + a + 1], order, sx, sy, sr,
                          sr2, flock, ux, uy, bx, by, bd, bj, count)
            if count > cap:
                return count, -1, -1
            # s1 is settled: only s2 can change, by law.pick's own rule
            k2, total = second(bx, by, bd, bj, before, count, k1, k2, total)
    return count, k1, k2


select = jit(_select, inline=True)


def _settle_py(bx: NDArray[np.float64], by: NDArray[np.float64], bj: NDArray[np.int64],
               k1: int, k2: int, count: int, flock: bool, xi: float, yi: float,
               tx: float, ty: float, ux: float, uy: float, flock_distance: float, d_u: float,
               any_side: bool) -> tuple[float, float, int, int]:
    """p_g of one robot from its selection ``k1, k2`` among ``count`` candidates
    (``decide_batch``'s middle).

    Returns:
        ``(gx, gy, j1, j2)``: p_g (robot frame) and the indices ``bj`` of s1 and s2, -1 for
        a virtual s1 or an absent neighbour.
    """
    if flock and count == 1:  # the virtual s1 along u, the lone robot as s2
        gx, gy = goal(flock_distance * ux, flock_distance * uy, bx[k1], by[k1], d_u, any_side)
        return gx, gy, -1, bj[k1]
    if count >= 2:
        gx, gy = goal(bx[k1], by[k1], bx[k2], by[k2], d_u, any_side)
        return gx, gy, bj[k1], bj[k2]
    if flock:  # nobody ahead: the target itself
        return tx - xi, ty - yi, -1, -1
    return 0.0, 0.0, -1, -1


_settle = jit(_settle_py, inline=True)
settle = _settle
