"""The whole TFA law for one robot as compiled code: ``agents.fast.decide`` in numba loops.

Rules:
1. A transcription, not a definition: the law is ``agents.controller.decide`` (the numpy
   law). Each function here repeats ``agents.fast``'s function of the same name, operation
   for operation and in the same order, and takes its selection, goal, speed and clip from
   ``agents.kernel.law`` (the batch kernel's, bit for bit the numpy law's), so the results
   agree with the numpy law to rounding and every discrete choice is its choice.
   ``tests/test_fast_law.py`` checks it, beside ``agents.fast``, against the numpy law with
   hypothesis, on random and degenerate inputs, for every option of ``Params``, to 1e-12.
2. ``Law`` is every ``Params`` field as a float (``law_of``): the modes and options become
   0/1, the safety ranges are computed once by ``agents.safety``'s own functions.
3. Plain loops; no clock, no RNG, no I/O. Points are rows ``(x, y)`` of float arrays in the
   robot's compass frame.
"""

from __future__ import annotations

import math
from dataclasses import fields
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from agents.controller import BACK, Params
from agents.kernel.jit import jit
from agents.kernel.law import command, goal, norm
from agents.motion import SETTLE_STEP
from agents.safety import FEASIBLE_EPS, TINY_NORMAL, neighbour_range, obstacle_range

INF = math.inf
#: The ``Params`` fields ``law_of`` turns into ``Law`` (rule 2): all of them, today.
FIELDS = frozenset({"d_u", "mode", "speed_model", "v_max", "gain", "period", "margin",
                    "virtual_distance", "irregular_rule", "radius", "safety", "safety_gain",
                    "safety_margin", "arrival", "rest_tolerance"})


class Law(NamedTuple):
    """``Params`` as the kernel reads it (rule 2); lengths in units, speeds in units/s."""

    flock: float
    flock_distance: float
    d_u: float
    any_side: float
    proportional: float
    v_max: float
    gain: float
    period: float
    margin: float
    settle: float
    rest: float
    safety: float
    safety_gain: float
    reach2: float
    reach_o2: float
    d: float
    d_o: float


def law_of(p: Params) -> Law | None:
    """``p`` as a ``Law``, or None when ``p`` has a field this module does not know (a law
    option added later: the caller then runs ``agents.fast``)."""
    if {f.name for f in fields(p)} - FIELDS:
        return None
    return Law(float(p.mode == "flock"), float(p.flock_distance), float(p.d_u),
               float(p.irregular_rule == "any_side"), float(p.speed_model == "proportional"),
               float(p.v_max), float(p.gain), float(p.period), float(p.margin),
               float(p.arrival == "settle"), float(p.rest_tolerance), float(p.safety != "off"),
               float(p.safety_gain),
               neighbour_range(p.radius, p.safety_margin, p.safety_gain, p.v_max) ** 2,
               obstacle_range(p.radius, p.safety_margin, p.safety_gain, p.v_max) ** 2,
               2.0 * float(p.radius) + float(p.safety_margin),
               float(p.radius) + float(p.safety_margin))


def _nominal(pts: NDArray[np.float64], ox: NDArray[np.float64], oy: NDArray[np.float64],
             ook: NDArray[np.bool_], aim: bool, tx: float, ty: float, law: Law,
             hold: bool) -> tuple[float, float]:
    """``agents.fast._nominal``: the velocity before safety (``aim``: a target is sensed)."""
    step = SETTLE_STEP if law.settle else 1.0
    if hold and law.settle:
        return command(0.0, 0.0, ox, oy, ook, 0, law.proportional > 0.0, law.v_max, law.gain,
                       law.period, law.margin, step)
    flock = law.flock > 0.0 and aim
    ux = 0.0
    uy = 0.0
    if flock:
        length = norm(tx, ty)
        d = length if length > 0 else 1.0
        ux = tx / d
        uy = ty / d
    k = pts.shape[0]
    count = 0
    for j in range(k):
        if not flock or pts[j, 0] * ux + pts[j, 1] * uy > 0.0:
            count += 1
    gx = 0.0
    gy = 0.0
    if count >= (1 if flock else 2):
        best = INF
        i1 = 0
        for j in range(k):
            if not flock or pts[j, 0] * ux + pts[j, 1] * uy > 0.0:
                dist = norm(pts[j, 0], pts[j, 1])
                if dist < best:
                    best = dist
                    i1 = j
        s1x = pts[i1, 0]
        s1y = pts[i1, 1]
        if flock and count == 1:  # s1 is the virtual point, s2 the lone robot
            s2x = s1x
            s2y = s1y
            s1x = law.flock_distance * ux
            s1y = law.flock_distance * uy
        else:
            best = INF
            i2 = 0
            for j in range(k):
                if j != i1 and (not flock or pts[j, 0] * ux + pts[j, 1] * uy > 0.0):
                    total = norm(pts[j, 0], pts[j, 1]) + norm(pts[j, 0] - s1x, pts[j, 1] - s1y)
                    if total < best:
                        best = total
                        i2 = j
            s2x = pts[i2, 0]
            s2y = pts[i2, 1]
        gx, gy = goal(s1x, s1y, s2x, s2y, law.d_u, law.any_side > 0.0)
    elif flock:
        gx = tx
        gy = ty
    if law.settle and norm(gx, gy) <= law.rest * law.d_u:
        gx = 0.0
        gy = 0.0
    return command(gx, gy, ox, oy, ook, 0, law.proportional > 0.0, law.v_max, law.gain,
                   law.period, law.margin, step)


nominal = jit(_nominal, inline=True)


def _project(u0x: float, u0y: float, a: NDArray[np.float64], b: NDArray[np.float64],
             c: int) -> tuple[float, float]:
    """``agents.fast._project``: the least change of ``u0`` within the half-planes
    ``a[k]·u <= b[k]`` (k < c), over its candidates in its order."""
    size = 2 + c + c * (c - 1) // 2
    px = np.empty(size)
    py = np.empty(size)
    ok = np.empty(size, np.bool_)
    px[0] = u0x
    py[0] = u0y
    ok[0] = True
    px[1] = 0.0
    py[1] = 0.0
    ok[1] = True
    q = 2
    for k in range(c):
        ax = a[k, 0]
        ay = a[k, 1]
        aa = ax * ax + ay * ay
        usable = aa > TINY_NORMAL
        s = aa if usable else 1.0
        excess = (ax * u0x + ay * u0y) - b[k]
        f = excess / s
        px[q] = u0x - f * ax
        py[q] = u0y - f * ay
        ok[q] = usable
        q += 1
    for j in range(c):
        for k in range(j + 1, c):
            a1x = a[j, 0]
            a1y = a[j, 1]
            a2x = a[k, 0]
            a2y = a[k, 1]
            aa1 = a1x * a1x + a1y * a1y
            aa2 = a2x * a2x + a2y * a2y
            det = a1x * a2y - a1y * a2x
            scale = math.sqrt(aa1 * aa2)
            regular = aa1 > TINY_NORMAL and aa2 > TINY_NORMAL and abs(det) > 1e-12 * scale
            sdet = det if regular else 1.0
            px[q] = (b[j] * a2y - b[k] * a1y) / sdet
            py[q] = (a1x * b[k] - a2x * b[j]) / sdet
            ok[q] = regular
            q += 1
    top = 0.0
    for k in range(c):
        if abs(b[k]) > top:
            top = abs(b[k])
    tol = FEASIBLE_EPS * (1.0 + top)
    best_cost = INF
    best = -1
    least_worst = INF
    least = 0
    for q in range(size):
        x = px[q] if ok[q] else 0.0
        y = py[q] if ok[q] else 0.0
        worst = -INF
        for k in range(c):
            w = x * a[k, 0] + y * a[k, 1] - b[k]
            if w > worst:
                worst = w
        if ok[q] and worst <= tol:
            dx = x - u0x
            dy = y - u0y
            cost = dx * dx + dy * dy
            if cost < best_cost or best < 0:
                best_cost = cost
                best = q
        if ok[q] and worst < least_worst:
            least_worst = worst
            least = q
    pick = best if best >= 0 else least
    if not ok[pick]:
        return 0.0, 0.0
    return px[pick], py[pick]


project = jit(_project, inline=True)


def _half_planes(pts: NDArray[np.float64], reach2: float, d: float, share: float, gain: float,
                 a: NDArray[np.float64], b: NDArray[np.float64], c: int) -> int:
    """``agents.fast._constraints``' loop over one kind of points: a row ``a·u <= b`` for each
    point nearer than sqrt(reach2), written from row ``c``; gives the rows written so far.
    ``share`` is ``agents.safety``'s divisor: 4 for a robot, 2 for an obstacle point."""
    for j in range(pts.shape[0]):
        x = pts[j, 0]
        y = pts[j, 1]
        sq = x * x + y * y
        if sq < reach2:
            a[c, 0] = x
            a[c, 1] = y
            b[c] = gain * (sq - d * d) / share
            c += 1
    return c


half_planes = jit(_half_planes, inline=True)


def _safe(vx: float, vy: float, pts: NDArray[np.float64], obs: NDArray[np.float64],
          law: Law) -> tuple[float, float]:
    """``agents.fast._safe``: ``(vx, vy)`` through the barrier (robots' half-planes first,
    then the obstacle points'), then clipped to v_max."""
    if not law.safety:
        return vx, vy
    size = pts.shape[0] + obs.shape[0]
    a = np.empty((size, 2))
    b = np.empty(size)
    c = half_planes(pts, law.reach2, law.d, 4.0, law.safety_gain, a, b, 0)
    c = half_planes(obs, law.reach_o2, law.d_o, 2.0, law.safety_gain, a, b, c)
    ux, uy = project(vx, vy, a, b, c)
    speed = math.sqrt(ux * ux + uy * uy)
    ratio = law.v_max / (speed if speed > 0.0 else 1.0)
    scale = ratio if ratio < 1.0 else 1.0  # min(1.0, ratio), as Python's min picks
    return ux * scale, uy * scale


safe = jit(_safe, inline=True)


def _rows(obs: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                             NDArray[np.bool_]]:
    """Obstacle points as ``law.command`` reads them: one row of x, of y, and a mask."""
    m = obs.shape[0]
    ox = np.empty((1, m))
    oy = np.empty((1, m))
    for j in range(m):
        ox[0, j] = obs[j, 0]
        oy[0, j] = obs[j, 1]
    return ox, oy, np.ones((1, m), np.bool_)


rows = jit(_rows, inline=True)


def _decide(pts: NDArray[np.float64], obs: NDArray[np.float64], aim: bool, tx: float,
            ty: float, law: Law) -> tuple[float, float]:
    """``agents.fast.decide``: the command ``(vx, vy)``, units/s, of a robot sensing ``pts``
    (shape ``(k, 2)``), obstacle points ``obs`` (shape ``(m, 2)``) and, when ``aim``, the
    target ``(tx, ty)``, compass frame, units."""
    ox, oy, ook = rows(obs)
    vx, vy = nominal(pts, ox, oy, ook, aim, tx, ty, law, False)
    if not law.safety and not law.settle:
        return vx, vy
    vx, vy = safe(vx, vy, pts, obs, law)
    if law.settle:
        sx = vx * law.period
        sy = vy * law.period
        moved = np.empty(pts.shape)
        for j in range(pts.shape[0]):
            moved[j, 0] = pts[j, 0] - sx
            moved[j, 1] = pts[j, 1] - sy
        mobs = np.empty(obs.shape)
        for j in range(obs.shape[0]):
            mobs[j, 0] = obs[j, 0] - sx
            mobs[j, 1] = obs[j, 1] - sy
        mx, my, mok = rows(mobs)
        wx, wy = nominal(moved, mx, my, mok, aim, tx - sx, ty - sy, law, False)
        wx, wy = safe(wx, wy, moved, mobs, law)
        if wx * vx + wy * vy < -BACK * (vx * vx + vy * vy):
            hx, hy = nominal(pts, ox, oy, ook, aim, tx, ty, law, True)
            vx, vy = safe(hx, hy, pts, obs, law)
    return vx, vy


decide = jit(_decide)


def decide_points(neighbours: NDArray[np.float64], obstacles: NDArray[np.float64],
                  target: tuple[float, float] | None, law: Law) -> tuple[float, float]:
    """``decide`` on arrays of shape ``(k, 2)`` and ``(m, 2)`` and a target or None."""
    aim = target is not None
    tx, ty = target if target is not None else (0.0, 0.0)
    pts = np.ascontiguousarray(neighbours, dtype=np.float64).reshape(-1, 2)
    obs = np.ascontiguousarray(obstacles, dtype=np.float64).reshape(-1, 2)
    vx, vy = decide(pts, obs, aim, float(tx), float(ty), law)
    return float(vx), float(vy)
