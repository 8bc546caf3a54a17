"""The TFA law for one robot in plain Python floats: ``agents.controller.decide``, fast.

Rules:
1. The numpy law (``agents.controller.decide_batch``) is the definition; this module is the
   same law for a batch of one, written out with Python floats so that one robot's decision
   does not pay for numpy's per-call overhead (about 40 small numpy calls per tick). Every
   step repeats the numpy step's float operations in the same order (``agents.vec``'s norm
   with its subnormal rule, the tie-breaking of ``argmin``: the lowest index, the sums in
   index order), so the results agree to rounding and every discrete choice (pair, half
   disc, centroid or apex, rest, feasibility, the ``settle`` look-ahead) is the numpy one.
   ``tests/test_fast_law.py`` checks it against the numpy law with hypothesis, on random and
   degenerate inputs, for every option of ``Params``, to 1e-12.
2. It covers every ``Params`` (both modes, speed models, irregular rules, arrivals, safety
   ``off`` and ``barrier``, with and without target and obstacles). Other laws (the
   baselines of ``agents.laws``) have no fast path: the agent runs their numpy law.
3. Pure: no clock, no RNG, no I/O. Points are ``(x, y)`` pairs in the robot's compass frame.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence

from agents.controller import BACK, Params
from agents.motion import SETTLE_STEP
from agents.safety import FEASIBLE_EPS, TINY_NORMAL, neighbour_range, obstacle_range
from agents.vec import _TINY

Vec = tuple[float, float]
#: A point as it comes in: ``(x, y)`` as a tuple or a list (``ndarray.tolist()`` rows).
Point = Sequence[float]
INF = math.inf
TINY = float(_TINY)


def _norm(x: float, y: float) -> float:
    """``agents.vec.norm_xy``: sqrt(x² + y²), 0 for a subnormal square."""
    sq = x * x + y * y
    return 0.0 if sq < TINY else math.sqrt(sq)


def _unit(x: float, y: float) -> Vec:
    length = _norm(x, y)
    d = length if length > 0 else 1.0
    return x / d, y / d


def _sign(x: float) -> float:
    return 1.0 if x > 0 else (-1.0 if x < 0 else 0.0)


def goal_position(s1: Point, s2: Point, d_u: float, irregular_rule: str) -> Vec:
    """``agents.tfa.goal_position`` for one pair."""
    segx, segy = s2[0] - s1[0], s2[1] - s1[1]
    length = _norm(segx, segy)
    too_far = length > 2.0 * d_u
    if irregular_rule == "any_side":
        too_far = too_far or _norm(*s1) > 2.0 * d_u or _norm(*s2) > 2.0 * d_u
    if too_far:
        return (s1[0] + s2[0]) / 3.0, (s1[1] + s2[1]) / 3.0
    pcx, pcy = 0.5 * (s1[0] + s2[0]), 0.5 * (s1[1] + s2[1])
    half = 0.5 * length
    h = math.sqrt(max(d_u * d_u - half * half, 0.0))
    if length > 0.0:
        nx, ny = -segy / length, segx / length
    else:
        nx, ny = 1.0, 0.0
    side = -(nx * pcx + ny * pcy)
    sign = _sign(side) if side != 0.0 else (-_sign(ny) if ny != 0.0 else -_sign(nx))
    sh = sign * h
    return pcx + sh * nx, pcy + sh * ny


def _argmin(values: list[float]) -> int:
    best, pick = INF, 0
    for j, value in enumerate(values):
        if value < best:
            best, pick = value, j
    return pick


def _nominal(pts: Sequence[Point], obs: Sequence[Point], target: Point | None, p: Params,
             hold: bool = False) -> Vec:
    """``agents.controller._nominal`` for one robot: the velocity before safety; a robot
    that ``hold``s (settle) has goal 0, so its pair is not selected at all."""
    if hold and p.arrival == "settle":
        return _command((0.0, 0.0), obs, p)
    flock = p.mode == "flock" and target is not None
    if flock:
        assert target is not None
        u = _unit(*target)
        ahead = [x * u[0] + y * u[1] > 0.0 for x, y in pts]
    else:
        ahead = [True] * len(pts)
    count = sum(ahead)
    need = 1 if flock else 2
    goal: Point
    if count >= need:
        dist = [_norm(x, y) if ok else INF for (x, y), ok in zip(pts, ahead, strict=True)]
        i1 = _argmin(dist)
        s1: Point = pts[i1]
        s2: Point
        if flock and count == 1:  # s1 is the virtual point, s2 the lone robot
            s1, s2 = (p.flock_distance * u[0], p.flock_distance * u[1]), s1
        else:
            total = [dist[j] + _norm(x - s1[0], y - s1[1]) if ahead[j] and j != i1 else INF
                     for j, (x, y) in enumerate(pts)]
            s2 = pts[_argmin(total)]
        goal = goal_position(s1, s2, p.d_u, p.irregular_rule)
    elif flock:
        assert target is not None
        goal = target
    else:
        goal = (0.0, 0.0)
    if p.arrival == "settle" and _norm(*goal) <= p.rest_tolerance * p.d_u:
        goal = (0.0, 0.0)
    return _command(goal, obs, p)


def _command(goal: Point, obs: Sequence[Point], p: Params) -> Vec:
    """The velocity toward ``goal`` (speed model, capped per period), plus the obstacle
    term, clipped to v_max (``_nominal``'s end)."""
    gdist = _norm(*goal)
    cruise = p.v_max if p.speed_model == "constant" else min(p.v_max, p.gain * gdist)
    step = SETTLE_STEP if p.arrival == "settle" else 1.0
    speed = min(cruise, step * gdist / p.period)
    ux, uy = _unit(*goal)
    vx, vy = ux * speed, uy * speed
    if obs:
        rx, ry = _repulsion(obs, p.margin)
        vx, vy = vx + p.v_max * rx, vy + p.v_max * ry
    return _clip(vx, vy, p.v_max)


def _repulsion(obs: Sequence[Point], margin: float) -> Vec:
    """``agents.avoidance.repulsion``: summed in index order from the first point's term."""
    terms = []
    for x, y in obs:
        dist = _norm(x, y)
        if dist > 0.0:
            strength = max(1.0 - dist / margin, 0.0)
            terms.append((-x / dist * strength, -y / dist * strength))
        else:
            terms.append((0.0, 0.0))
    tx, ty = terms[0]
    for x, y in terms[1:]:
        tx, ty = tx + x, ty + y
    return tx, ty


def _clip(vx: float, vy: float, v_max: float) -> Vec:
    """``agents.motion.clip_speed``."""
    speed = _norm(vx, vy)
    scale = min(1.0, v_max / (speed if speed > 0 else 1.0))
    return vx * scale, vy * scale


@functools.lru_cache(maxsize=16)
def _reaches(p: Params) -> tuple[float, float, float, float]:
    """The constants of ``_constraints`` for ``p``: squared ranges, D and D_o (units², units)."""
    return (neighbour_range(p.radius, p.safety_margin, p.safety_gain, p.v_max) ** 2,
            obstacle_range(p.radius, p.safety_margin, p.safety_gain, p.v_max) ** 2,
            2.0 * float(p.radius) + float(p.safety_margin),
            float(p.radius) + float(p.safety_margin))


def _constraints(pts: Sequence[Point], obs: Sequence[Point],
                 p: Params) -> tuple[list[Vec], list[float]]:
    """``agents.safety.constraints`` for one robot: the half-planes a·u <= b, robots first."""
    reach, reach_o, d, d_o = _reaches(p)
    gain = p.safety_gain
    a: list[Vec] = []
    b: list[float] = []
    for x, y in pts:
        sq = x * x + y * y
        if sq < reach:
            a.append((x, y))
            b.append(gain * (sq - d * d) / 4.0)
    for x, y in obs:
        sq = x * x + y * y
        if sq < reach_o:
            a.append((x, y))
            b.append(gain * (sq - d_o * d_o) / 2.0)
    return a, b


def _project(u0: Vec, a: list[Vec], b: list[float]) -> Vec:
    """``agents.safety.project`` for one robot."""
    cands: list[Vec] = [u0, (0.0, 0.0)]
    usable_c = [True, True]
    c = len(a)
    if c:
        aa = [ax * ax + ay * ay for ax, ay in a]
        usable = [v > TINY_NORMAL for v in aa]
        for k in range(c):
            ax, ay = a[k]
            s = aa[k] if usable[k] else 1.0
            excess = (ax * u0[0] + ay * u0[1]) - b[k]
            f = excess / s
            cands.append((u0[0] - f * ax, u0[1] - f * ay))
            usable_c.append(usable[k])
        for j in range(c):
            for k in range(j + 1, c):
                (a1x, a1y), (a2x, a2y), b1, b2 = a[j], a[k], b[j], b[k]
                det = a1x * a2y - a1y * a2x
                scale = math.sqrt(aa[j] * aa[k])
                regular = usable[j] and usable[k] and abs(det) > 1e-12 * scale
                sdet = det if regular else 1.0
                cands.append(((b1 * a2y - b2 * a1y) / sdet, (a1x * b2 - a2x * b1) / sdet))
                usable_c.append(regular)
    tol = FEASIBLE_EPS * (1.0 + max((abs(v) for v in b), default=0.0))
    best_cost, best = INF, -1
    least_worst, least = INF, 0
    for q, ((px, py), ok) in enumerate(zip(cands, usable_c, strict=True)):
        if not ok:
            px, py = 0.0, 0.0
        worst = max((px * ax + py * ay - bk for (ax, ay), bk in zip(a, b, strict=True)),
                    default=-INF)
        if ok and worst <= tol:
            dx, dy = px - u0[0], py - u0[1]
            cost = dx * dx + dy * dy
            if cost < best_cost or best < 0:
                best_cost, best = cost, q
        if ok and worst < least_worst:
            least_worst, least = worst, q
    pick = best if best >= 0 else least
    px, py = cands[pick] if usable_c[pick] else (0.0, 0.0)
    return px, py


def _safe(vel: Vec, pts: Sequence[Point], obs: Sequence[Point], p: Params) -> Vec:
    """``agents.controller.safe_velocity`` for one robot."""
    if p.safety == "off":
        return vel
    a, b = _constraints(pts, obs, p)
    ux, uy = _project(vel, a, b)
    speed = math.sqrt(ux * ux + uy * uy)
    scale = min(1.0, p.v_max / (speed if speed > 0.0 else 1.0))
    return ux * scale, uy * scale


def decide(neighbours: Sequence[Point], obstacles: Sequence[Point], target: Point | None,
           params: Params) -> Vec:
    """``agents.controller.decide`` for one robot, in Python floats (rule 1).

    Args:
        neighbours: ``k`` sensed robots ``(x, y)``, compass frame, units, in the reply's order.
        obstacles: ``m`` nearest obstacle points ``(x, y)``, compass frame, units.
        target: The target relative to the robot, units, or None.
        params: The robot's control parameters.

    Returns:
        The velocity command ``(vx, vy)``, units/s, compass frame.
    """
    vel = _nominal(neighbours, obstacles, target, params)
    if params.safety == "off" and params.arrival != "settle":
        return vel
    vel = _safe(vel, neighbours, obstacles, params)
    if params.arrival == "settle":
        sx, sy = vel[0] * params.period, vel[1] * params.period
        pts = [(x - sx, y - sy) for x, y in neighbours]
        obs = [(x - sx, y - sy) for x, y in obstacles]
        moved = None if target is None else (target[0] - sx, target[1] - sy)
        then = _safe(_nominal(pts, obs, moved, params), pts, obs, params)
        if then[0] * vel[0] + then[1] * vel[1] < -BACK * (vel[0] * vel[0] + vel[1] * vel[1]):
            vel = _safe(_nominal(neighbours, obstacles, target, params, hold=True),
                        neighbours, obstacles, params)
    return vel
