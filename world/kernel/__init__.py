"""The batch simulator's compiled law: exact SR-limited selection and TFA in numba loops.

Rules:
1. One law. ``agents.controller.decide_batch`` is the definition; this package repeats it as
   plain loops (``agents.kernel.law``, ``world.kernel.scan``) for speed, and the tests prove the
   two equal, bit for bit, on random and degenerate inputs and on whole ``tfa sim`` runs.
2. What it implements: the law of ``agents.controller.Params`` with the fields in ``KNOWN``
   (aggregate/flock, constant/proportional, both irregular rules, disc obstacles). A field
   outside ``KNOWN`` (a law option added later) is fine only at its default, which is the
   paper's behaviour; at any other value ``unsupported`` names it and the batch simulator runs
   the numpy law instead (``batch.kernel = "auto"``), or refuses (``"compiled"``).
3. Neighbours come from per-robot lists kept from call to call (``world.kernel.lists``): a
   robot whose list still certifies its selection (that module's rule 3) is decided on it;
   the others get a new list from a cell list (O(n) to build; kept from call to call while
   robots stay within ``LAG``·h of their cells, its bounds counting that lag), decided on it
   when it certifies, else by a ring scan until a bound proves that nobody farther can be
   selected (``world.kernel.scan``, rule 2). One parallel kernel a call does all three. The
   lists start afresh on the first call, when n changes, and when robots moved ``REORDER``·SR
   in all. Obstacle points come from ``world.sensing.obstacle_points``, the numpy path's own
   function.
4. Importing this package imports numba; the first call of a kernel compiles it (seconds), and
   later processes load it from numba's cache (``agents.kernel.jit``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import MISSING, dataclass, fields
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from agents.controller import Decision, Params
from world.kernel.lists import CAPACITY, LIST_SLACK, decide_parallel, decide_serial
from world.kernel.padded import decide_padded
from world.kernel.scan import PARALLEL_FROM, build_grid
from world.kernel.slots import (
    advance_parallel,
    advance_serial,
    in_cells_parallel,
    in_cells_serial,
    unslot_move_parallel,
    unslot_move_serial,
    unslot_parallel,
)
from world.neighbour_search import SearchStats
from world.sensing import obstacle_points

#: The ``Params`` fields the kernel implements, every value of each.
KNOWN = frozenset({"d_u", "mode", "speed_model", "v_max", "gain", "period", "margin",
                   "virtual_distance", "irregular_rule"})
#: Robots per cell on average over the swarm's bounding box (a speed knob, never a result).
ROBOTS_PER_CELL = 1.0
#: The lists' skin, in units of SR (``world.kernel.lists`` rule 1; a speed knob, never a result).
SKIN = 0.5
#: The list slots are put in cell order again once D grew this many SR (a speed knob).
REORDER = 4.0
#: A list made afresh first holds the robots within FIRST·SR + skin (a speed knob): when
#: that decides the robot (most do) the ring scan is spared.
FIRST = 0.6
#: A list is put in order of the distances now once two robots may have come this many skins
#: closer since its distances were taken (``world.kernel.lists`` rule 7; a speed knob).
REFRESH = 0.2
#: The ring scan's cell list is kept until robots may have left their cells by this many h.
LAG = 0.25
#: Cells are at least SR / MAX_RINGS wide, so a lone robot scans at most that many rings.
MAX_RINGS = 8


def unsupported(params: Any) -> str | None:
    """Why the kernel cannot run this law (rule 2), or None when it can.

    Args:
        params: An ``agents.controller.Params`` (any dataclass with its fields).
    """
    for f in fields(params):
        if f.name in KNOWN:
            continue
        value = getattr(params, f.name)
        if f.default is MISSING or value != f.default:
            return f"the compiled kernel does not implement Params.{f.name} = {value!r}"
    return None


def _clock() -> float:
    return 0.0


@dataclass
class Grid:
    """The cell list of one tick (``scan.build_grid``) and its shape."""

    cx: NDArray[np.int64]
    cy: NDArray[np.int64]
    start: NDArray[np.int64]
    order: NDArray[np.int64]
    nx: int
    ny: int
    h: float
    x0: float
    y0: float
    inv: float
    slack: float


def grid(px: NDArray[np.float64], py: NDArray[np.float64], sr: float) -> Grid:
    """The cell list over the robots ``(px, py)`` (world frame, units), cells of side h."""
    n = len(px)
    x0, y0 = float(px.min()), float(py.min())
    ex, ey = float(px.max()) - x0, float(py.max()) - y0
    area = max(ex, sr) * max(ey, sr)
    h = max(math.sqrt(area * ROBOTS_PER_CELL / n), sr / MAX_RINGS)
    inv = 1.0 / h
    nx, ny = int(ex * inv) + 1, int(ey * inv) + 1
    cx, cy, start, order = build_grid(px, py, x0, y0, inv, nx, ny)
    # Cell bounds are exact but for the rounding of (x − x0)/h: far below this, in units.
    slack = 1e-12 * (max(abs(x0), abs(y0), abs(x0 + ex), abs(y0 + ey)) + h)
    return Grid(cx, cy, start, order, nx, ny, h, x0, y0, inv, slack)


class CompiledLaw:
    """The TFA law of ``params`` for a swarm, on exact SR-limited neighbour sets.

    Args:
        params: The law's parameters; must be supported (``unsupported`` is None).
        sr: Sensing range, units.
        obstacles: Shape ``(m, 3)``: ``cx, cy, r`` per disc.
        target: Shape ``(2,)``, world frame, or None.

    Attributes:
        seconds: Wall time of the last ``decide`` or ``move`` by phase (``grid``: cells,
            list slots, obstacle points and the results put back in robot order, ``law``:
            the lists, the scan and the law), from the clock handed to it.
        rescanned: How many robots of the last ``decide`` got a new list (a first list that
            decided them, or the ring scan).
        skin: The lists' skin, units (``world.kernel.lists`` rule 1).

    Raises:
        ValueError: when the law is not supported.
    """

    def __init__(self, params: Params, sr: float, obstacles: ArrayLike,
                 target: ArrayLike | None) -> None:
        reason = unsupported(params)
        if reason is not None:
            raise ValueError(reason)
        self.params = params
        self.sr = float(sr)
        self.obstacles = np.asarray(obstacles, dtype=np.float64).reshape(-1, 3)
        self.target = None if target is None else np.asarray(target, dtype=np.float64)
        self.flock = params.mode == "flock" and self.target is not None
        self.seconds: dict[str, float] = {}
        self.rescanned = 0
        self.skin = SKIN * self.sr
        self._robot = self._slot = self._ident = np.zeros(0, dtype=np.int64)
        self._nbr = np.zeros((0, CAPACITY), dtype=np.int32)
        self._dist = np.zeros((0, CAPACITY), dtype=np.float32)
        self._cnt = np.zeros(0, dtype=np.int64)
        self._rad = np.zeros(0)
        self._stamp = np.zeros((0, 2))
        self._moved = self._sorted_at = 0.0
        self._grid: Grid | None = None
        self._scratch: dict[str, NDArray[Any]] = {}
        self._grid_robot = self._grid_slot = self._robot
        self._cells_at = 0.0

    def _buf(self, name: str, shape: tuple[int, ...], dtype: type) -> NDArray[Any]:
        """A scratch array kept from call to call (its content is the caller's to fill)."""
        buf = self._scratch.get(name)
        if buf is None or buf.shape != shape:
            buf = self._scratch[name] = np.empty(shape, dtype=dtype)
        return buf

    def _slots(self, pos: NDArray[np.float64]
               ) -> tuple[NDArray[np.float64], Grid, NDArray[np.int64], NDArray[np.int64],
                          float, float]:
        """Positions by list slot, shape ``(n, 2)``, D now (``world.kernel.lists`` rules 2 and
        4), and the cell list as ``_cells`` gives it, with ``sx``/``sy`` buffers holding the
        positions in its cell order.

        The lists start afresh on the first call, when n changed, when D overflowed, or when
        D grew by ``REORDER``·SR since the slots were last put in cell order (a speed knob:
        slots in cell order keep a list's robots close in memory). The arrays are kept
        buffers, rewritten by the next call.
        """
        n = len(pos)
        xy = self._buf("xy", (n, 2), np.float64)
        sx, sy = self._buf("sx", (n,), np.float64), self._buf("sy", (n,), np.float64)
        if len(self._robot) == n:
            step = advance_parallel if n >= PARALLEL_FROM else advance_serial
            moved = step(pos, self._robot, xy, self._moved)
            if math.isfinite(moved) and moved - self._sorted_at <= REORDER * self.sr:
                self._moved = moved
                return (xy, *self._cells(xy, sx, sy, moved), moved)
        g = grid(np.ascontiguousarray(pos[:, 0]), np.ascontiguousarray(pos[:, 1]), self.sr)
        self._robot = g.order
        self._ident = np.arange(n, dtype=np.int64)
        self._slot = np.empty_like(g.order)
        self._slot[g.order] = self._ident
        # The same cells over list slots (which are in cell order), for the ring scan.
        cells = self._grid = dataclasses.replace(g, order=self._ident)
        self._grid_robot, self._grid_slot, self._cells_at = g.order, self._ident, 0.0
        np.take(pos, self._robot, axis=0, out=xy)  # take: far faster than pos[...] here
        sx[:], sy[:] = xy[:, 0], xy[:, 1]
        self._nbr = np.zeros((n, CAPACITY), dtype=np.int32)
        self._dist = np.zeros((n, CAPACITY), dtype=np.float32)
        self._cnt = np.zeros(n, dtype=np.int64)
        self._rad = np.full(n, -1.0)
        self._stamp = np.zeros((n, 2))
        self._moved = self._sorted_at = 0.0
        return xy, cells, self._grid_robot, self._grid_slot, 0.0, 0.0

    def _cells(self, xy: NDArray[np.float64], sx: NDArray[np.float64],
               sy: NDArray[np.float64], moved: float
               ) -> tuple[Grid, NDArray[np.int64], NDArray[np.int64], float]:
        """The cell list for new lists and the ring scan, over list slots, with the robot
        index of each sorted slot, the sorted slot of each list slot, and its lag (units):
        how far a robot may now be from the cell it was sorted into. The cell list is kept
        while its lag is below ``LAG``·h: every bound of the scan counts the lag with the
        cells' slack (``world.kernel.scan`` rule 2).

        Args:
            xy: Shape ``(n, 2)``: positions now by list slot, units.
            sx, sy: Shape ``(n,)``: written with the same in the order of the cell list
                returned (``world.kernel.slots`` rule 5).
            moved: D now (``world.kernel.lists`` rule 2), units.
        """
        lag = (moved - self._cells_at) * (1.0 + LIST_SLACK)
        if self._grid is None or not lag <= LAG * self._grid.h:
            xs, ys = np.ascontiguousarray(xy[:, 0]), np.ascontiguousarray(xy[:, 1])
            self._grid = grid(xs, ys, self.sr)
            self._grid_robot = self._robot[self._grid.order]
            self._grid_slot = np.empty_like(self._grid.order)
            self._grid_slot[self._grid.order] = self._ident
            self._cells_at, lag = moved, 0.0
            np.take(xs, self._grid.order, out=sx)
            np.take(ys, self._grid.order, out=sy)
        else:
            fill = in_cells_parallel if len(xy) >= PARALLEL_FROM else in_cells_serial
            fill(self._grid.order, xy, sx, sy)
        return self._grid, self._grid_robot, self._grid_slot, lag

    def decide(self, positions: ArrayLike, rows: ArrayLike | None = None, *,
               clock: Callable[[], float] | None = None
               ) -> tuple[Decision, NDArray[np.intp], NDArray[np.intp]]:
        """The law for ``rows`` (default: every robot), as ``NeighbourCache.decide`` returns it.

        Args:
            positions: Shape ``(n, 2)``, finite, world frame, units.
            rows: Shape ``(r,)``, distinct robot indices: the robots that decide now.
            clock: A timer for ``seconds``.

        Returns:
            ``(decision, s1, s2)``: the decision of each of ``rows`` (its i1/i2 are robot
            indices, like s1/s2), and the robot indices of s1 and s2, -1 where s1 is the
            virtual point or a neighbour is absent.

        Raises:
            ValueError: when ``rows`` lists a robot twice.
        """
        tick = clock or _clock
        vel, goal, s1, s2 = self._run(positions, rows, tick)
        if rows is None:  # by slot: into robot order
            t = tick()
            vel, goal = self._unslot(vel), self._unslot(goal)
            s1, s2 = np.take(s1, self._slot), np.take(s2, self._slot)
            self.seconds["grid"] += tick() - t
        i1, i2 = s1.astype(np.intp, copy=False), s2.astype(np.intp, copy=False)
        return Decision(velocity=vel, goal=goal, i1=i1, i2=i2), i1, i2

    def move(self, positions: ArrayLike, dt: float, *,
             clock: Callable[[], float] | None = None
             ) -> tuple[NDArray[np.float64], NDArray[np.float64], bool]:
        """A batch tick: every robot's command, and its position after moving by it for ``dt``
        (``world.kernel.slots`` rule 4: as ``world.physics.advance``).

        Args:
            positions: Shape ``(n, 2)``, finite, world frame, units.
            dt: The tick, s.
            clock: A timer for ``seconds``.

        Returns:
            ``(velocity, positions, finite)``: new arrays of shape ``(n, 2)`` (units/s,
            units), and whether every new position is finite."""
        tick = clock or _clock
        pos = np.ascontiguousarray(np.asarray(positions, dtype=np.float64).reshape(-1, 2))
        rows = self._run(pos, None, tick)[0]
        t = tick()
        vel, new = np.empty_like(rows), np.empty_like(rows)
        step = unslot_move_parallel if len(rows) >= PARALLEL_FROM else unslot_move_serial
        finite = bool(step(self._slot, rows, pos, float(dt), vel, new))
        self.seconds["grid"] += tick() - t
        return vel, new, finite

    def stats(self, rows: int) -> SearchStats:
        """The last call's work as ``NeighbourCache`` reports it, for ``rows`` deciding robots:
        those given a new list count as decided on the full SR set."""
        return SearchStats(rebuilt=self.rescanned > 0, fast=rows - self.rescanned,
                           full=self.rescanned, seconds=dict(self.seconds))

    def _unslot(self, rows: NDArray[np.float64]) -> NDArray[np.float64]:
        """A new array of ``rows`` (shape ``(n, 2)``, by slot) in robot order."""
        if len(rows) < PARALLEL_FROM:
            return np.take(rows, self._slot, axis=0)
        out = np.empty_like(rows)
        unslot_parallel(self._slot, rows, out)
        return out

    def _run(self, positions: ArrayLike, rows: ArrayLike | None, tick: Callable[[], float]
             ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64],
                        NDArray[np.int64]]:
        """``decide``'s outputs: by slot (kept buffers, rewritten by the next call) when
        ``rows`` is None, else new arrays by row; also sets ``seconds`` and ``rescanned``."""
        pos = np.ascontiguousarray(np.asarray(positions, dtype=np.float64).reshape(-1, 2))
        n = len(pos)
        t0 = tick()
        xy, g, grobot, gslot, lag, moved = self._slots(pos)
        if rows is None:  # rows in slot order, put back in robot order by the caller
            r, rowof, at = n, self._ident, xy
            vel, goal = self._buf("vel", (r, 2), np.float64), self._buf("goal", (r, 2), np.float64)
            s1, s2 = self._buf("s1", (r,), np.int64), self._buf("s2", (r,), np.int64)
        else:
            sel = np.asarray(rows, dtype=np.int64)
            r = len(sel)
            rowof = np.full(n, -1, dtype=np.int64)
            rowof[self._slot[sel]] = np.arange(r)
            if np.count_nonzero(rowof >= 0) != r:  # a robot listed twice would get one row
                raise ValueError("rows must be distinct robot indices")
            at = pos[sel]
            vel, goal = np.empty((r, 2)), np.empty((r, 2))
            s1, s2 = np.empty(r, dtype=np.int64), np.empty(r, dtype=np.int64)
        if len(self.obstacles):
            pts, ook = obstacle_points(at, self.obstacles, self.sr)
            ox, oy = np.ascontiguousarray(pts[..., 0]), np.ascontiguousarray(pts[..., 1])
        else:
            ox = oy = np.zeros((r, 0))
            ook = np.zeros((r, 0), dtype=bool)
        p = self.params
        tx, ty = (0.0, 0.0) if self.target is None else (float(self.target[0]),
                                                         float(self.target[1]))
        sr, flock, fd, d_u = self.sr, self.flock, float(p.flock_distance), float(p.d_u)
        any_side, prop = p.irregular_rule == "any_side", p.speed_model == "proportional"
        v_max, gain = float(p.v_max), float(p.gain)
        period, margin = float(p.period), float(p.margin)
        sx, sy = self._scratch["sx"], self._scratch["sy"]
        t1 = tick()
        kernel = decide_parallel if r >= PARALLEL_FROM else decide_serial
        renewed = kernel(rowof, xy, self._robot, self._nbr, self._dist, self._cnt, self._rad,
                         self._stamp, moved, FIRST * self.sr + self.skin, self.skin,
                         REFRESH * self.skin, g.x0, g.y0,
                         g.start, g.order, grobot, gslot, sx, sy, g.nx, g.ny, g.h, g.inv,
                         g.slack + lag, sr, flock, tx, ty, fd, d_u, any_side, prop, v_max, gain,
                         period, margin, ox, oy, ook, vel, goal, s1, s2)
        self.seconds = {"grid": t1 - t0, "law": tick() - t1}
        self.rescanned = int(renewed)
        return vel, goal, s1, s2


def decide_padded_batch(neighbours: ArrayLike, neighbour_valid: ArrayLike, obstacles: ArrayLike,
                        obstacle_valid: ArrayLike, target: ArrayLike | None,
                        params: Params) -> Decision:
    """The compiled law on ``decide_batch``'s own arguments (same shapes, same result)."""
    reason = unsupported(params)
    if reason is not None:
        raise ValueError(reason)
    pts = np.ascontiguousarray(neighbours, dtype=np.float64)
    n = pts.shape[0]
    pts = pts.reshape(n, -1, 2)
    ok = np.ascontiguousarray(neighbour_valid, dtype=bool).reshape(n, pts.shape[1])
    obs = np.asarray(obstacles, dtype=np.float64).reshape(n, -1, 2)
    ook = np.ascontiguousarray(obstacle_valid, dtype=bool).reshape(n, obs.shape[1])
    flock = params.mode == "flock" and target is not None
    tgt = (np.zeros((n, 2)) if target is None
           else np.ascontiguousarray(target, dtype=np.float64).reshape(n, 2))
    vel, goal = np.empty((n, 2)), np.empty((n, 2))
    i1, i2 = np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64)
    decide_padded(pts, ok, flock, tgt, float(params.flock_distance), float(params.d_u),
                  params.irregular_rule == "any_side", params.speed_model == "proportional",
                  float(params.v_max), float(params.gain), float(params.period),
                  float(params.margin), np.ascontiguousarray(obs[..., 0]),
                  np.ascontiguousarray(obs[..., 1]), ook, vel, goal, i1, i2)
    return Decision(velocity=vel, goal=goal, i1=i1.astype(np.intp), i2=i2.astype(np.intp))


__all__ = ["KNOWN", "CompiledLaw", "Grid", "decide_padded_batch", "grid", "unsupported"]
