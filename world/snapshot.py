"""World snapshots: the scenario with every body's current position, as a scenario file.

Rules:
1. A snapshot is a valid scenario TOML (``world/scenario``): the world's own scenario with
   ``swarm.start = "positions"``, ``swarm.positions`` = the positions at the snapshot and
   ``runtime.start_tick`` = its tick, so ``tfa world SNAPSHOT.toml`` resumes the bodies where
   they were and world time where it was (``t = tick * dt`` goes on from the snapshot's).
   Velocities, commands and liveliness are not kept (agents re-command; the watchdog holds
   bodies still until then).
2. Floats are written with ``repr``: positions round-trip bit for bit.
3. The world service writes it with ``world.files.write_atomic`` (no fsync: it runs on the
   physics thread, once a second), so a reader never sees half.
"""

from __future__ import annotations

import copy

import numpy as np
from numpy.typing import ArrayLike

from world.scenario import Scenario, to_toml


def snapshot_toml(scenario: Scenario, positions: ArrayLike, t: float, tick: int) -> str:
    """The snapshot text.

    Args:
        scenario: The running world's scenario.
        positions: Shape ``(n, 2)``, world frame, units, of every body (present or not).
        t: World time of the snapshot, s.
        tick: Physics tick of the snapshot.
    """
    raw = copy.deepcopy(scenario.raw)
    swarm = raw.setdefault("swarm", {})
    swarm["start"] = "positions"
    swarm["positions"] = np.asarray(positions, dtype=np.float64).reshape(-1, 2).tolist()
    raw.setdefault("runtime", {})["start_tick"] = int(tick)
    return f"# tfa world snapshot at t={t!r} s, tick {tick}\n" + to_toml(raw)
