"""The robots' list slots from call to call: how far they moved, and their results put back.

Rules:
1. Slots. ``world.kernel.lists`` keeps robots in list slots (a permutation, rule 4 there);
   ``robot[k]`` is the robot in slot k. Only the functions here read positions by robot into
   slots, or results by slot back into robot order.
2. Displacement. ``advance`` bounds every robot's move since the previous call by m, the
   largest of them rounded upward, and adds it to the total D (rounded upward too), so any
   later D − D_i bounds how far any robot moved since D_i, however many calls it sat out
   (``world.kernel.lists`` rule 2). The largest move is a max over chunks, so the thread count
   never changes D.
3. Plain loops; no clock, no RNG, no I/O; every kernel here writes only its outputs.
4. The tick's end. ``unslot_move`` puts the velocities back in robot order and moves each
   robot by them for dt as ``world.physics.advance`` does (p + v·dt, the same two roundings:
   no fused multiply-add, ``agents.kernel.jit`` rule 1), in one pass: the batch simulator's
   tick then reads and writes its (n, 2) arrays once, not in four numpy passes.
5. Reads at random, writes in order. The positions go into slots (``advance``) and into cell
   order (``in_cells``) in two kernels, each reading at random and writing in order. At
   N = 1e5 on 2 threads, one loop writing into cell order at random took 0.71–0.72 ms a call
   run alone and 0.92–0.99 interleaved with the two, which took 0.40–0.41 alone and
   0.80–0.87 interleaved; the one loop took as long on one thread as on two. Written as two
   loops in one kernel, they took as long as the one.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from agents.kernel.jit import jit, prange, renamed
from world.kernel.scan import CHUNK

#: Upward rounding of each move and of D (rule 2), far above a few ulps.
UP = 1e-12


def _advance(pos: NDArray[np.float64], robot: NDArray[np.int64], xy: NDArray[np.float64],
             total: float) -> float:
    """D after this call's moves (rule 2): ``total`` plus an upper bound of the largest
    |p_k − p'_k| over robots, units, where p' are the positions of the previous call.

    ``xy`` (shape ``(n, 2)``, by slot) holds p' and is overwritten with the positions ``pos``
    (shape ``(n, 2)``, by robot) by slot; ``robot[k]`` is the robot in slot k. The largest
    move is a max over chunks, so the thread count never changes D.
    """
    n = robot.shape[0]
    chunks = (n + CHUNK - 1) // CHUNK
    most = np.zeros(max(chunks, 1))
    for c in prange(chunks):
        m = 0.0
        for k in range(c * CHUNK, min(n, (c + 1) * CHUNK)):
            j = robot[k]
            x = pos[j, 0]
            y = pos[j, 1]
            dx = x - xy[k, 0]
            dy = y - xy[k, 1]
            d = dx * dx + dy * dy
            if d > m:
                m = d
            xy[k, 0] = x
            xy[k, 1] = y
        most[c] = m
    up = math.sqrt(most.max()) * (1.0 + UP) + 1e-150  # squares below the smallest float read as 0
    return (total + up) * (1.0 + UP)


advance_parallel = jit(_advance, parallel=True)
advance_serial = jit(renamed(_advance, "_advance_serial"))


def _in_cells(order: NDArray[np.int64], xy: NDArray[np.float64], sx: NDArray[np.float64],
              sy: NDArray[np.float64]) -> None:
    """Rule 5: ``sx``, ``sy`` (shape ``(n,)``) get the positions ``xy`` (shape ``(n, 2)``, by
    slot) in cell order; ``order[g]`` is the slot at place g."""
    n = order.shape[0]
    for c in prange((n + CHUNK - 1) // CHUNK):
        for g in range(c * CHUNK, min(n, (c + 1) * CHUNK)):
            k = order[g]
            sx[g] = xy[k, 0]
            sy[g] = xy[k, 1]


in_cells_parallel = jit(_in_cells, parallel=True)
in_cells_serial = jit(renamed(_in_cells, "_in_cells_serial"))


def _unslot(slot: NDArray[np.int64], rows: NDArray[np.float64],
            out: NDArray[np.float64]) -> None:
    """Rows by slot (shape ``(n, 2)``) copied into robot order: robot i's row of ``out`` is
    slot ``slot[i]``'s."""
    n = slot.shape[0]
    for c in prange((n + CHUNK - 1) // CHUNK):
        for i in range(c * CHUNK, min(n, (c + 1) * CHUNK)):
            k = slot[i]
            out[i, 0] = rows[k, 0]
            out[i, 1] = rows[k, 1]


unslot_parallel = jit(_unslot, parallel=True)


def _unslot_move(slot: NDArray[np.int64], rows: NDArray[np.float64],
                 pos: NDArray[np.float64], dt: float, vel: NDArray[np.float64],
                 new: NDArray[np.float64]) -> bool:
    """Rule 4: ``vel`` gets ``rows`` (shape ``(n, 2)``, by slot) in robot order, and ``new``
    each robot's position ``pos`` (shape ``(n, 2)``, by robot, units) moved by it for ``dt``
    (s). Says whether every new position is finite."""
    n = slot.shape[0]
    chunks = (n + CHUNK - 1) // CHUNK
    bad = np.zeros(max(chunks, 1), np.bool_)
    for c in prange(chunks):
        for i in range(c * CHUNK, min(n, (c + 1) * CHUNK)):
            k = slot[i]
            vx = rows[k, 0]
            vy = rows[k, 1]
            vel[i, 0] = vx
            vel[i, 1] = vy
            x = pos[i, 0] + vx * dt
            y = pos[i, 1] + vy * dt
            new[i, 0] = x
            new[i, 1] = y
            if not (math.isfinite(x) and math.isfinite(y)):
                bad[c] = True
    return not bad.any()


unslot_move_parallel = jit(_unslot_move, parallel=True)
unslot_move_serial = jit(renamed(_unslot_move, "_unslot_move_serial"))
