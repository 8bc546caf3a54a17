"""The TFA law for one robot, as scalar compiled code: selection, goal, speed, repulsion, clip.

Rules:
1. This is a transcription, not a definition. The law is ``agents.controller.decide_batch``
   (with ``agents.neighbours.select_pairs``, ``agents.tfa.goal_position`` and
   ``agents.avoidance.repulsion``); every function here repeats one of those, operation for
   operation and in the same order, so its results are the same floats, bit for bit
   (``tests/test_kernel_law.py`` proves it with hypothesis on random and degenerate inputs).
2. Lengths are ``agents.vec.norm``: sqrt(x·x + y·y), read as 0 when x·x + y·y is subnormal.
3. Ties go to the lowest index, as numpy's argmin over candidates in increasing index does.
4. Plain loops and scalars; no allocation, no clock, no RNG, no I/O.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from agents.kernel.jit import jit

#: Squared lengths below this are subnormal and read as 0 (``agents.vec``).
TINY = float(np.finfo(np.float64).tiny)


def _norm(x: float, y: float) -> float:
    sq = x * x + y * y
    if sq < TINY:
        return 0.0
    return math.sqrt(sq)


norm = jit(_norm, inline=True)


def _wins(value: float, index: int, best: float, best_index: int, held: bool) -> bool:
    """Rule 3 for one candidate against the one ``held`` so far: it wins when nothing is held,
    when its value is less, or when equal with a lower index (every selection here and in
    ``world.kernel`` decides by this)."""
    return not held or value < best or (value == best and index < best_index)


wins = jit(_wins, inline=True)


def _second(bx: NDArray[np.float64], by: NDArray[np.float64], bd: NDArray[np.float64],
            bj: NDArray[np.int64], lo: int, hi: int, k1: int, k2: int,
            best: float) -> tuple[int, float]:
    """s2 over the candidates ``lo..hi`` (s1 at slot ``k1``) against ``(k2, best)`` so far:
    the least path |p_j| + |p_j − p_s1| by ``wins``; gives the new ``(k2, best)``."""
    sx = bx[k1]
    sy = by[k1]
    for k in range(lo, hi):
        if k == k1 or bd[k] > best:  # the path is at least |p_j|: it cannot win
            continue
        total = bd[k] + norm(bx[k] - sx, by[k] - sy)
        if wins(total, bj[k], best, bj[k2], k2 >= 0):
            k2 = k
            best = total
    return k2, best


second = jit(_second, inline=True)


def _pick(bx: NDArray[np.float64], by: NDArray[np.float64], bd: NDArray[np.float64],
          bj: NDArray[np.int64], count: int) -> tuple[int, int, float]:
    """``select_pairs`` on ``count`` candidates (robot frame ``bx, by``, lengths ``bd``,
    indices ``bj`` in any order): s1 nearest, s2 the least |p_j| + |p_j − p_s1|.

    Returns:
        ``(k1, k2, total)``: slots in the buffers, -1 when there are fewer than one (two)
        candidates, and s2's path length (inf without s2).
    """
    k1 = -1
    for k in range(count):
        if wins(bd[k], bj[k], bd[k1], bj[k1], k1 >= 0):
            k1 = k
    if count < 2:
        return k1, -1, math.inf
    k2, best = second(bx, by, bd, bj, 0, count, k1, -1, math.inf)
    return k1, k2, best


pick = jit(_pick, inline=True)


def _goal(s1x: float, s1y: float, s2x: float, s2y: float, d_u: float,
          any_side: bool) -> tuple[float, float]:
    """``agents.tfa.goal_position`` of one robot at the origin, units."""
    segx = s2x - s1x
    segy = s2y - s1y
    length = norm(segx, segy)
    two = 2.0 * d_u
    too_far = length > two
    if any_side:
        too_far = too_far or norm(s1x, s1y) > two or norm(s2x, s2y) > two
    if too_far:
        return (s1x + s2x) / 3.0, (s1y + s2y) / 3.0
    pcx = 0.5 * (s1x + s2x)
    pcy = 0.5 * (s1y + s2y)
    half = 0.5 * length
    hh = d_u * d_u - half * half
    h = math.sqrt(hh) if hh > 0.0 else 0.0
    if length > 0.0:
        nx = -segy / length
        ny = segx / length
    else:  # coincident neighbours: a vertical segment, normal +x
        nx = 1.0
        ny = 0.0
    side = -(nx * pcx + ny * pcy)
    if side != 0.0:
        sign = 1.0 if side > 0.0 else -1.0
    elif ny != 0.0:  # collinear: the apex with n_y < 0
        sign = -1.0 if ny > 0.0 else 1.0
    else:
        sign = -1.0 if nx > 0.0 else (1.0 if nx < 0.0 else -0.0)
    sh = sign * h
    return pcx + sh * nx, pcy + sh * ny


goal = jit(_goal, inline=True)


def _command(gx: float, gy: float, ox: NDArray[np.float64], oy: NDArray[np.float64],
             ook: NDArray[np.bool_], row: int, proportional: bool, v_max: float, gain: float,
             period: float, margin: float, step: float = 1.0) -> tuple[float, float]:
    """The velocity toward p_g = ``(gx, gy)``: the speed model, capped at step·|p_g|/period
    (``step``: ``agents.motion.SETTLE_STEP`` for ``arrival = "settle"``, else 1), plus
    v_max · repulsion of the obstacle points ``(ox, oy)[row]`` (shape ``(r, m)``, mask
    ``ook``, none when m = 0), clipped to v_max (``decide_batch``'s last lines), units/s."""
    gdist = norm(gx, gy)
    cruise = v_max
    if proportional:
        g = gain * gdist
        cruise = v_max if v_max <= g else g
    cap = step * gdist / period  # 1·x is x: the same float for the paper's arrival
    speed = cruise if cruise <= cap else cap
    scale = gdist if gdist > 0.0 else 1.0
    vx = gx / scale * speed
    vy = gy / scale * speed
    m = ox.shape[1]
    if m:
        rx = 0.0
        ry = 0.0
        for k in range(m):
            px = ox[row, k]
            py = oy[row, k]
            dist = norm(px, py)
            strength = 1.0 - dist / margin
            if not strength > 0.0:
                strength = 0.0
            if dist > 0.0 and ook[row, k]:
                rx += -px / dist * strength
                ry += -py / dist * strength
        vx = vx + v_max * rx
        vy = vy + v_max * ry
    speed2 = norm(vx, vy)
    ratio = v_max / (speed2 if speed2 > 0.0 else 1.0)
    factor = 1.0 if ratio >= 1.0 else ratio
    return vx * factor, vy * factor


command = jit(_command, inline=True)
