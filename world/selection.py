"""The neighbours the law selects on ground truth: what the metrics measure and the views draw.

Rules:
1. Pure: numpy and scipy only, no clock, no RNG, no I/O.
2. The selection is the law's own: ``agents.controller.nominal_batch`` (the law before its
   safety step, which never changes who is selected) with the scenario's
   ``Params`` (aggregation: nearest, then least path; flocking: among SA_d toward the target,
   with a virtual s1 when one robot is ahead), on candidates from ``world.sensing.candidates``
   through ``world.neighbour_search.NeighbourCache`` (exact, SR-limited). Nothing here
   re-derives a piece of the law.
3. Obstacles do not change who is selected (they only add repulsion to the velocity), so they
   are not asked for.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from agents.controller import Decision, Params, flock_direction, nominal_batch
from world.neighbour_search import NeighbourCache

#: The aggregation law, for callers that give no parameters (d_u does not change a selection).
AGGREGATE = Params(d_u=1.0)


def selected_pairs(positions: ArrayLike, sr: float, params: Params | None = None,
                   target: ArrayLike | None = None,
                   k: int = 16) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Each robot's (s1, s2) as the law selects them, exact.

    Args:
        positions: Shape ``(n, 2)``, world frame, units; rows must be finite.
        sr: Sensing range, units; a robot exactly at SR is sensed.
        params: The law's parameters (``Scenario.params()``); None means aggregation.
        target: Shape ``(2,)``, world-frame target; used when ``params.mode`` is ``"flock"``.
        k: Robots per cached list: a speed knob, never a result (``NeighbourCache``).

    Returns:
        ``(i1, i2)``, each shape ``(n,)``: row indices of s1 and s2, -1 where a robot senses
        fewer than one (i1) or two (i2) robots, or where s1 is flocking's virtual point.
    """
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    n = len(pos)
    law = params or AGGREGATE
    none = np.full(n, -1, dtype=np.intp)
    if n < 2:
        return none, none.copy()
    rel_target = None
    if law.mode == "flock" and target is not None:
        rel_target = np.asarray(target, dtype=np.float64).reshape(1, 2) - pos
    empty = np.zeros((n, 0, 2))
    no_obstacle = np.zeros((n, 0), dtype=bool)

    def decide(rows: NDArray[np.intp], rel: NDArray[np.float64],
               valid: NDArray[np.bool_]) -> Decision:
        tgt = None if rel_target is None else rel_target[rows]
        return nominal_batch(rel, valid, empty[rows], no_obstacle[rows], tgt, law)

    ahead = None if rel_target is None else flock_direction(rel_target)
    cache = NeighbourCache(sr, k=(max(1, int(k)), 4 * max(1, int(k))))
    _, s1, s2 = cache.decide(pos, np.arange(n), decide, ahead)
    return s1, s2
