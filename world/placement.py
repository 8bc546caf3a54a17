"""Start positions that keep bodies apart: no two robots closer than 2·radius, none on an obstacle.

With ``control.safety`` on, "apart" means the barrier's own distances (``agents.safety``):
centres 2·radius + safety_margin apart and radius + safety_margin from an obstacle, so the run
starts inside the safe set the certificate keeps.

Rules:
1. Every draw comes from the caller's seeded ``np.random.Generator``: same scenario, seed and
   n, same positions, bit for bit. No clock, no I/O.
2. ``swarm.start = "box"``: all n robots are first drawn uniformly in the box in one call (so a
   start that already keeps bodies apart, as every start of the paper's point robots does, is
   exactly the draw it always was). Then, in increasing index, each robot that is closer than
   2·radius to a robot placed before it, or closer than radius to an obstacle's surface, is
   drawn again, up to ``MAX_TRIES`` times.
3. ``swarm.start = "positions"``: the listed positions are checked, never moved.
4. Radius 0 is the paper's points: nothing is checked or redrawn (a point may start anywhere,
   as before bodies existed), so every figure scenario starts where it always did.
5. A start that cannot be placed raises ``ConfigError`` naming the scenario file and what did
   not fit.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from protocol.errors import ConfigError

if TYPE_CHECKING:
    from world.scenario import Scenario

#: Draws per robot before the start is declared impossible.
MAX_TRIES = 2000


def _obstacle_overlap(points: NDArray[np.float64], obstacles: NDArray[np.float64],
                      radius: float) -> NDArray[np.bool_]:
    """Shape ``(k,)``: which points are closer than ``radius`` to some disc's surface."""
    if not len(obstacles):
        return np.zeros(len(points), dtype=bool)
    rel = points[:, None, :] - obstacles[None, :, :2]
    dist = np.sqrt((rel * rel).sum(axis=-1))
    near: NDArray[np.bool_] = (dist < obstacles[None, :, 2] + radius).any(axis=1)
    return near


def _pair_conflicts(pos: NDArray[np.float64], radius: float) -> NDArray[np.intp]:
    """Robots closer than 2·``radius`` to a robot of lower index (the later one of a pair)."""
    if len(pos) < 2:
        return np.zeros(0, dtype=np.intp)
    pairs = cKDTree(pos).query_pairs(2.0 * radius, output_type="ndarray").reshape(-1, 2)
    # query_pairs is inclusive; a pair at exactly 2·radius touches and is allowed.
    gap = pos[pairs[:, 0]] - pos[pairs[:, 1]]
    pairs = pairs[np.sqrt((gap * gap).sum(axis=1)) < 2.0 * radius]
    return np.unique(pairs.max(axis=1)).astype(np.intp)


def _gaps(scenario: Scenario) -> tuple[float, float]:
    """(least centre distance, least clearance to an obstacle), units."""
    radius = float(scenario.body.radius)
    extra = scenario.control.safety_margin if scenario.control.safety != "off" else 0.0
    return 2.0 * radius + extra, radius + extra


def check_positions(scenario: Scenario, pos: NDArray[np.float64]) -> None:
    """Refuses listed start positions whose bodies overlap each other or an obstacle.

    Raises:
        ConfigError: naming the file, ``swarm.positions`` and the robot.
    """
    if scenario.body.radius <= 0.0:
        return
    apart, clear = _gaps(scenario)
    obstacles = scenario.geometry().obstacles
    bad = _pair_conflicts(pos, apart / 2.0)
    if bad.size:
        raise ConfigError(f"{scenario.source}: swarm.positions: robot {int(bad[0])} is closer "
                          f"than {apart} (2·body.radius, + control.safety_margin with safety "
                          f"on) to another robot")
    on = np.flatnonzero(_obstacle_overlap(pos, obstacles, clear))
    if on.size:
        raise ConfigError(f"{scenario.source}: swarm.positions: robot {int(on[0])} is closer "
                          f"than {clear} to an obstacle (body.radius, + control.safety_margin)")


def box_positions(scenario: Scenario, rng: np.random.Generator, n: int) -> NDArray[np.float64]:
    """``n`` start positions in the scenario's box, bodies apart (rule 2).

    Returns:
        Shape ``(n, 2)``, world frame, units.

    Raises:
        ConfigError: when some robot cannot be placed in ``MAX_TRIES`` draws.
    """
    sw = scenario.swarm
    center = np.asarray(sw.box_center, dtype=np.float64)
    half = 0.5 * np.asarray(sw.box_size, dtype=np.float64)
    lo, hi = center - half, center + half
    pos = rng.uniform(lo, hi, size=(n, 2))
    radius = float(scenario.body.radius)
    if radius <= 0.0:
        return pos
    apart, clear = _gaps(scenario)
    obstacles = scenario.geometry().obstacles
    redo = np.union1d(_pair_conflicts(pos, apart / 2.0),
                      np.flatnonzero(_obstacle_overlap(pos, obstacles, clear)))
    if not redo.size:
        return pos
    placed = np.ones(n, dtype=bool)
    placed[redo] = False
    for i in redo:
        for _ in range(MAX_TRIES):
            gap = pos[placed] - pos[i]
            fits = bool((np.sqrt((gap * gap).sum(axis=1)) >= apart).all())
            if fits and not _obstacle_overlap(pos[i:i + 1], obstacles, clear)[0]:
                break
            pos[i] = rng.uniform(lo, hi)
        else:
            raise ConfigError(
                f"{scenario.source}: scenario {scenario.name!r} cannot place {n} robots of "
                f"body.radius {radius} in swarm.box_size {list(sw.box_size)} (no place for "
                f"robot {int(i)} after {MAX_TRIES} draws): enlarge the box or shrink the body")
        placed[i] = True
    return pos
