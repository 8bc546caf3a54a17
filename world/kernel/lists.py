"""Persistent per-robot neighbour lists (Verlet lists) that spare most ticks the ring scan.

Rules:
1. A list. A robot given a new list (``fresh``) first lists every other robot within
   ``first`` (= FIRST·SR + skin) of it, and takes its selection on that list (rule 3 at
   D = D_i). When that cannot decide, the ring scan (``world.kernel.scan``) does, and the list
   is every robot within R_i = min(path length of s2, SR) + skin (SR + skin without s2).
   Lists are nearest first; the stamp D_i is the displacement total D then. When more than
   ``CAPACITY`` robots are that near, the nearest are kept and R_i shrinks below the nearest
   one left out. A robot left out was farther than R_i then. ``first`` and the skin are speed
   knobs: any values give the same results.
2. Displacement. D is the total of every call's largest move, rounded upward
   (``world.kernel.slots`` rule 2), so D − D_i bounds how far any robot moved since i's list
   was built, however many calls robot i sat out.
3. Certificate. A robot left out of i's list is now at least L = R_i − 2·(D − D_i) from i
   (minus a relative slack far above rounding). The selection on the list, taken with
   ``world.kernel.scan``'s membership rule on the current positions, is the selection on the
   full SR set when L > SR (the list holds the whole SR set), or when the list has at least
   two candidates and L exceeds the path length of its s2 (a robot left out is farther than
   s1 and than that path, so it can be neither s1 nor s2 nor tie with them; the count can only
   be larger, and only 0, 1 or ≥ 2 matters). Otherwise the robot gets a new list (rule 1).
   ``decide`` does all of it in one parallel loop over slots.
4. Slots. Robots live in list slots (a permutation, in cell order when it was made, so that a
   list's robots are close in memory); lists hold slots, and candidates carry robot indices,
   so ties still go to the lowest robot index (``law.pick``): neither the order of a list nor
   the tick it was built changes a result, and each robot is decided by one thread.
5. Plain loops; no clock, no RNG, no I/O; every kernel here writes only its outputs and the
   lists of the robots it decides. No array variable is rebound in ``decide``'s loop over
   robots (a crowd's larger buffers live in ``fresh`` alone): numba counts the references
   of such an array with atomic operations at every robot, which took half of a one-thread
   tick at N = 1e5 (a debugger on numba's ``NRT_incref``/``NRT_decref`` counted 4
   increments and 7 decrements a robot). For the same reason ``scan_list`` is inlined.
6. Fewer square roots, same floats. A list also keeps each robot's distance at D'_i,
   rounded down (float32, and 0 below 1e-37, where float32 is subnormal and rounds by up to
   7e-46); now that robot is at least that minus 2·(D − D'_i) away. ``scan_list`` reads a list in
   order and stops once every robot left is surely farther than the nearest seen (for s1),
   then surely farther than (best path + d1)/2 (for s2: a path is at least 2·|p_j| − d1); it
   takes a length only where the squared length can reach the least (s1) or that bound (s2).
   Every comparison that decides is still ``law.pick``'s, on ``law.norm``'s lengths; bounds
   are only used with a relative slack far above rounding, and not at all below 1e-139
   units, where ``law.norm`` reads tiny differences as 0.
7. Fresh bounds. D'_i is D_i when the list is built. Once 2·(D − D'_i) passes ``refresh``,
   the list's distances are taken now (``resort``): two passes of exchanges of neighbours in
   the list (entries 0 and 1, 2 and 3, ..., then 1 and 2, ...) put robots that passed each
   other back in order,
   each distance becomes a bound as in rule 6, lowered to the least bound after it, and D'_i
   becomes D. So the bounds never decrease along the list (rule 6 stops on that), rule 6
   prunes about as well as on a new list, and the members, R_i and D_i (rule 3) stay. Why
   not a full insertion sort: its branches mispredict, and at N = 1e5 it took 12 ms a tick
   for all lists ten ticks after their build against 3.3 ms right after one (lists of 24
   robots with 13 pairs out of order on average). ``refresh`` is a speed knob: any value
   gives the same results.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from agents.kernel.jit import jit, prange, renamed
from agents.kernel.law import command, norm, wins
from world.kernel.gather import GATHER, gather, lower_bounds
from world.kernel.scan import BUFFER, CHUNK, select, settle

#: Robots a list holds at most (rule 1).
CAPACITY = 32
#: Relative slack of rule 3's certificate, far above the rounding of its few operations.
LIST_SLACK = 1e-9
#: Squared lengths below this are compared by their lengths (rule 6): far above the subnormal
#: range, where ``law.norm`` reads a length as 0.
FLOOR = 1e-280
#: Below this half path length (units) rule 6 prunes nothing: a length of a difference below
#: 1.5e-154 reads as 0 (``law.norm``), which the triangle inequality must not meet.
SMALL = 1e-139


def _take(j: int, xi: float, yi: float, xy: NDArray[np.float64], robot: NDArray[np.int64],
          sr: float, sr2: float, inside: float, flock: bool, ux: float, uy: float,
          bx: NDArray[np.float64], by: NDArray[np.float64], bq: NDArray[np.float64],
          bj: NDArray[np.int64], count: int) -> bool:
    """Writes slot ``j``'s robot into the buffers at ``count`` when it is a candidate
    (``scan`` rule 3: within SR by ``law.norm``, ahead in flocking); says whether it was."""
    rx = xy[j, 0] - xi
    ry = xy[j, 1] - yi
    sq = rx * rx + ry * ry
    if sq > sr2 or (sq >= inside and not norm(rx, ry) <= sr):
        return False
    if flock and not rx * ux + ry * uy > 0.0:
        return False
    bx[count] = rx
    by[count] = ry
    bq[count] = sq
    bj[count] = robot[j]
    return True


take = jit(_take, inline=True)


def _scan_list(k: int, xi: float, yi: float, xy: NDArray[np.float64],
               robot: NDArray[np.int64], nbr: NDArray[np.int32], dist: NDArray[np.float32],
               m: int, apart: float, sr: float, flock: bool, ux: float, uy: float,
               bx: NDArray[np.float64], by: NDArray[np.float64], bq: NDArray[np.float64],
               bj: NDArray[np.int64]) -> tuple[int, int, int, float]:
    """``law.pick`` over the candidates (``scan`` rule 3) of slot ``k``'s list (rule 6).

    Args:
        apart: 2·(D − D_k), rounded up: how much closer any two robots may be than at the
            list's build, units.
        bx, by, bq, bj: Buffers of the list's capacity: the candidates seen (robot frame,
            squared lengths, robot indices).

    Returns:
        ``(count, k1, k2, total)``: candidates seen, ``law.pick``'s slots of s1 and s2 among
        them (-1 when absent) and s2's path length (inf without s2), as over the whole list.
    """
    sr2 = sr * sr * (1.0 + 1e-9)  # only skips what is surely beyond SR
    inside = sr * sr * (1.0 - 1e-9)  # below it, surely within SR (inf when sr² overflows)
    count = 0
    t = 0
    k1 = -1
    low = math.inf
    d1 = math.inf
    edge = math.inf
    while t < m:  # s1: up to the first robot surely farther than the nearest seen
        if dist[k, t] - apart > edge:
            break
        j = nbr[k, t]
        t += 1
        if not take(j, xi, yi, xy, robot, sr, sr2, inside, flock, ux, uy, bx, by, bq, bj,
                    count):
            continue
        sq = bq[count]
        if sq <= (low if low >= FLOOR else FLOOR) * (1.0 + LIST_SLACK):
            d = norm(bx[count], by[count])  # else its length is surely above the least seen
            if wins(d, bj[count], d1, bj[k1], k1 >= 0):
                k1 = count
                d1 = d
                edge = (d1 if d1 >= SMALL else SMALL) * (1.0 + LIST_SLACK)
            if sq < low:
                low = sq
        count += 1
    if count < 1:
        return count, k1, -1, math.inf
    sx = bx[k1]
    sy = by[k1]
    k2 = -1
    best = math.inf
    far = math.inf
    half = math.inf
    at = 0
    while True:  # s2: the seen ones, then up to the first robot surely beyond ``half``
        if at == count:
            if t == m or dist[k, t] - apart > half:
                break
            j = nbr[k, t]
            t += 1
            if not take(j, xi, yi, xy, robot, sr, sr2, inside, flock, ux, uy, bx, by, bq, bj,
                        count):
                continue
            count += 1
        kk = at
        at += 1
        if kk == k1 or bq[kk] > far:
            continue  # its path is at least 2·|p| − d1 > best
        total = norm(bx[kk], by[kk]) + norm(bx[kk] - sx, by[kk] - sy)
        if wins(total, bj[kk], best, bj[k2], k2 >= 0):
            k2 = kk
            best = total
            half = 0.5 * (best + d1) * (1.0 + LIST_SLACK)
            if half < SMALL:
                half = math.inf
            far = half * half
    return count, k1, k2, best


# Inlined: a call passes its nine arrays and their reference counts, about 8% of a
# ``tfa bench sim`` tick at N = 1e5 (compiling takes about 10 s more on a fresh clone).
scan_list = jit(_scan_list, inline=True)


def _resort(k: int, xi: float, yi: float, xy: NDArray[np.float64], nbr: NDArray[np.int32],
            dist: NDArray[np.float32], m: int, keys: NDArray[np.float64]) -> None:
    """Slot ``k``'s list nearly in order of the distances now, with those as its bounds
    (rule 7). Its members stay; only their order and their bounds change."""
    for t in range(m):
        j = nbr[k, t]
        rx = xy[j, 0] - xi
        ry = xy[j, 1] - yi
        keys[t] = rx * rx + ry * ry
    row = nbr[k]
    for odd in range(2):  # adjacent exchanges, written as selects: no branch to mispredict
        for t in range(odd, m - 1, 2):
            a = keys[t]
            b = keys[t + 1]
            ja = row[t]
            jb = row[t + 1]
            swap = a > b
            keys[t] = b if swap else a
            keys[t + 1] = a if swap else b
            row[t] = jb if swap else ja
            row[t + 1] = ja if swap else jb
    lower_bounds(keys, m, dist[k])
    bound = dist[k]
    for t in range(m - 2, -1, -1):  # never decreasing along the list (rule 6's stops)
        bound[t] = min(bound[t], bound[t + 1])


resort = jit(_resort, inline=True)


def _fresh(k: int, xi: float, yi: float, x0: float, y0: float, start: NDArray[np.int64],
           order: NDArray[np.int64], grobot: NDArray[np.int64], gslot: NDArray[np.int64],
           sx: NDArray[np.float64], sy: NDArray[np.float64], nx: int, ny: int, h: float,
           inv: float, slack: float, xy: NDArray[np.float64], robot: NDArray[np.int64],
           nbr: NDArray[np.int32], dist: NDArray[np.float32], cnt: NDArray[np.int64],
           rad: NDArray[np.float64], stamp: NDArray[np.float64], moved: float, first: float,
           skin: float, sr: float, flock: bool, ux: float, uy: float, keys: NDArray[np.float64],
           ids: NDArray[np.int64],
           bx: NDArray[np.float64], by: NDArray[np.float64], bd: NDArray[np.float64],
           bj: NDArray[np.int64]) -> tuple[int, int, int]:
    """A new list for slot ``k`` and its selection: first every robot within ``first`` is
    listed and the selection taken on that list (rule 3 with D = D_k); where that cannot
    decide, the ring scan (``scan.select``) does, and the list is rule 1's.

    Returns:
        ``(count, k1, k2)``: the selection as ``scan_list`` gives it, in the buffers. For a
        crowd that outgrows them, ``select`` runs again on larger ones, and s1 and s2 are
        copied into entries 0 and 1 of the buffers (``settle`` reads only those two).
    """
    over_sr = sr * (1.0 + LIST_SLACK)
    g = gslot[k]
    ti = (xi - x0) * inv
    tj = (yi - y0) * inv
    cnt[k], rad[k] = gather(g, xi, yi, ti, tj, first, start, order, sx, sy, nx, ny, h, inv,
                            slack, nbr[k], dist[k], keys, ids)
    stamp[k, 0] = moved
    stamp[k, 1] = moved
    count, k1, k2, total = scan_list(k, xi, yi, xy, robot, nbr, dist, cnt[k], 0.0, sr, flock,
                                     ux, uy, bx, by, bd, bj)
    low = rad[k] * (1.0 - LIST_SLACK)
    if low > over_sr or (count >= 2 and low > total * (1.0 + LIST_SLACK)):
        return count, k1, k2
    # The list is too short to decide: the ring scan. The buffers are never rebound here or
    # in ``decide``: an array rebound in a loop costs atomic reference counts every robot.
    count, k1, k2 = select(g, xi, yi, ti, tj, start, grobot, sx, sy, nx, ny, h, inv, slack,
                           sr, flock, ux, uy, bx, by, bd, bj)
    cx, cy, cd, cj = bx, by, bd, bj
    while count > cx.shape[0]:  # a crowd: larger buffers, and this robot again
        size = 2 * count
        cx = np.empty(size)
        cy = np.empty(size)
        cd = np.empty(size)
        cj = np.empty(size, np.int64)
        count, k1, k2 = select(g, xi, yi, ti, tj, start, grobot, sx, sy, nx, ny, h, inv,
                               slack, sr, flock, ux, uy, cx, cy, cd, cj)
    reach = sr
    if k2 >= 0:
        path = cd[k2] + norm(cx[k2] - cx[k1], cy[k2] - cy[k1])
        reach = path if path < sr else sr
    cnt[k], rad[k] = gather(g, xi, yi, ti, tj, reach + skin, start, order, sx, sy, nx, ny, h,
                            inv, slack, nbr[k], dist[k], keys, ids)
    if cx.shape[0] > bx.shape[0]:  # s1 and s2 into the caller's buffers
        if k1 >= 0:
            bx[0] = cx[k1]
            by[0] = cy[k1]
            bj[0] = cj[k1]
            k1 = 0
        if k2 >= 0:
            bx[1] = cx[k2]
            by[1] = cy[k2]
            bj[1] = cj[k2]
            k2 = 1
    return count, k1, k2


fresh = jit(_fresh)


def _decide(rowof: NDArray[np.int64], xy: NDArray[np.float64], robot: NDArray[np.int64],
            nbr: NDArray[np.int32], dist: NDArray[np.float32], cnt: NDArray[np.int64],
            rad: NDArray[np.float64], stamp: NDArray[np.float64], moved: float, first: float,
            skin: float, refresh: float, x0: float, y0: float, start: NDArray[np.int64],
            order: NDArray[np.int64], grobot: NDArray[np.int64], gslot: NDArray[np.int64],
            sx: NDArray[np.float64], sy: NDArray[np.float64], nx: int, ny: int, h: float,
            inv: float, slack: float, sr: float, flock: bool, tx: float, ty: float,
            flock_distance: float, d_u: float, any_side: bool, proportional: bool,
            v_max: float, gain: float, period: float, margin: float, ox: NDArray[np.float64],
            oy: NDArray[np.float64], ook: NDArray[np.bool_], vel: NDArray[np.float64],
            goal_out: NDArray[np.float64], s1: NDArray[np.int64],
            s2: NDArray[np.int64]) -> int:
    """The law for the deciding robots: on their lists where these certify the selection
    (rule 3), else on a new list or the ring scan (``fresh``), which renews the list.

    Robots live in list slots (rule 4): slot k holds robot ``robot[k]``.

    Args:
        rowof: Shape ``(n,)``: the output row of the robot in each slot, -1 when it does not
            decide now.
        xy: Shape ``(n, 2)``: world positions now by slot, units.
        robot: Shape ``(n,)``: the robot index of each slot.
        nbr, dist, cnt, rad, stamp: The lists by slot (shape ``(n, CAPACITY)``, slots), their
            distances (units, rule 6), lengths, radii R_i (units, -1 without a list) and
            stamps (shape ``(n, 2)``: D_i and D'_i, units); rewritten for the robots given a
            new list, and by rule 7.
        moved: D now (rule 2), units; first: the radius of a first list, units; skin: rule
            1's skin, units; refresh: rule 7's bound, units.
        x0, y0, start, nx, ny, h, inv: ``scan.build_grid``'s cell list over list slots, as
            ``scan.select`` takes it; slack: its slack, units, with its lag (``scan`` rule 2).
        order, grobot: Shape ``(n,)``: the list slot and the robot index of each sorted slot;
            gslot: the sorted slot of each list slot.
        sx, sy: Shape ``(n,)``: positions now in cell order, units.
        ox, oy, ook: Shape ``(r, m)``: obstacle points of row ``q`` in its frame, and mask.
        vel, goal_out, s1, s2: Outputs as ``padded.decide_padded``'s, by row (s1, s2 are robot
            indices).
        The rest are the scalars of ``agents.controller.Params`` and the target (world frame).

    Returns:
        How many robots were given a new list.
    """
    n = rowof.shape[0]
    over_sr = sr * (1.0 + LIST_SLACK)
    chunks = (n + CHUNK - 1) // CHUNK
    renewed = np.zeros(chunks, np.int64)
    for c in prange(chunks):
        keys = np.empty(GATHER)
        ids = np.empty(GATHER, np.int64)
        bx = np.empty(BUFFER)
        by = np.empty(BUFFER)
        bq = np.empty(BUFFER)
        bj = np.empty(BUFFER, np.int64)
        for k in range(c * CHUNK, min(n, (c + 1) * CHUNK)):
            q = rowof[k]
            if q < 0:
                continue
            xi = xy[k, 0]
            yi = xy[k, 1]
            ux = 0.0
            uy = 0.0
            if flock:
                rtx = tx - xi
                rty = ty - yi
                length = norm(rtx, rty)
                scale = length if length > 0.0 else 1.0
                ux = rtx / scale
                uy = rty / scale
            reach = rad[k]
            apart = 2.0 * (moved - stamp[k, 0]) * (1.0 + LIST_SLACK)
            low = reach * (1.0 - LIST_SLACK) - apart
            kept = False
            if reach >= 0.0 and low > 0.0:
                near = 2.0 * (moved - stamp[k, 1]) * (1.0 + LIST_SLACK)
                if near > refresh:
                    resort(k, xi, yi, xy, nbr, dist, cnt[k], keys)
                    stamp[k, 1] = moved
                    near = 0.0
                count, k1, k2, total = scan_list(k, xi, yi, xy, robot, nbr, dist, cnt[k],
                                                 near, sr, flock, ux, uy, bx, by, bq, bj)
                kept = low > over_sr or (count >= 2 and low > total * (1.0 + LIST_SLACK))
            if not kept:
                renewed[c] += 1
                count, k1, k2 = fresh(
                    k, xi, yi, x0, y0, start, order, grobot, gslot, sx, sy, nx, ny, h, inv,
                    slack, xy, robot, nbr, dist, cnt, rad, stamp, moved, first, skin, sr, flock,
                    ux, uy, keys, ids, bx, by, bq, bj)
            gx, gy, j1, j2 = settle(bx, by, bj, k1, k2, count, flock, xi, yi, tx, ty, ux, uy,
                                    flock_distance, d_u, any_side)
            vx, vy = command(gx, gy, ox, oy, ook, q, proportional, v_max, gain, period, margin)
            vel[q, 0] = vx
            vel[q, 1] = vy
            goal_out[q, 0] = gx
            goal_out[q, 1] = gy
            s1[q] = j1
            s2[q] = j2
    return int(renewed.sum())


decide_parallel = jit(_decide, parallel=True)
decide_serial = jit(renamed(_decide, "_decide_serial"))
