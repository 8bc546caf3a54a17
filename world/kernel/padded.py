"""The compiled law on ``decide_batch``'s own padded inputs: what the property tests compare
with the numpy law.

Rules:
1. ``decide_padded`` is the per-robot code of ``world.kernel.lists.decide`` (``law.pick``,
   ``scan.settle``, ``law.command``) on candidates given as padded arrays with a mask, as
   ``agents.controller.decide_batch`` takes them, instead of found in a cell list.
2. Plain loops; no clock, no RNG, no I/O.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from agents.kernel.jit import jit
from agents.kernel.law import command, norm, pick
from world.kernel.scan import settle


def _decide_padded(pts: NDArray[np.float64], ok: NDArray[np.bool_], flock: bool,
                   tgt: NDArray[np.float64], flock_distance: float, d_u: float,
                   any_side: bool, proportional: bool, v_max: float, gain: float,
                   period: float, margin: float, ox: NDArray[np.float64],
                   oy: NDArray[np.float64], ook: NDArray[np.bool_], vel: NDArray[np.float64],
                   goal_out: NDArray[np.float64], i1: NDArray[np.int64],
                   i2: NDArray[np.int64]) -> None:
    """The law on ``decide_batch``'s padded inputs (rule 4): candidates ``pts`` (n, K, 2) with
    mask ``ok`` (n, K), targets ``tgt`` (n, 2) relative (read when ``flock``), obstacle points
    ``ox, oy`` (n, M) with mask ``ook``; outputs as ``world.kernel.lists.decide``'s, i1/i2
    column indices."""
    n, width = ok.shape
    bx = np.empty(max(width, 1))
    by = np.empty(max(width, 1))
    bd = np.empty(max(width, 1))
    bj = np.empty(max(width, 1), np.int64)
    for i in range(n):
        ux = 0.0
        uy = 0.0
        if flock:
            length = norm(tgt[i, 0], tgt[i, 1])
            scale = length if length > 0.0 else 1.0
            ux = tgt[i, 0] / scale
            uy = tgt[i, 1] / scale
        count = 0
        for k in range(width):
            rx = pts[i, k, 0]
            ry = pts[i, k, 1]
            if not ok[i, k] or (flock and not rx * ux + ry * uy > 0.0):
                continue
            bx[count] = rx
            by[count] = ry
            bd[count] = norm(rx, ry)
            bj[count] = k
            count += 1
        k1, k2, _ = pick(bx, by, bd, bj, count)
        gx, gy, j1, j2 = settle(bx, by, bj, k1, k2, count, flock, 0.0, 0.0, tgt[i, 0],
                                tgt[i, 1], ux, uy, flock_distance, d_u, any_side)
        vx, vy = command(gx, gy, ox, oy, ook, i, proportional, v_max, gain, period, margin)
        vel[i, 0] = vx
        vel[i, 1] = vy
        goal_out[i, 0] = gx
        goal_out[i, 1] = gy
        i1[i] = j1
        i2[i] = j2


decide_padded = jit(_decide_padded)
