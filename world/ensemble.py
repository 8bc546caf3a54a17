"""Many seeds of one scenario as one vectorised run, bit for bit the independent runs.

Rules:
1. Every seed is its own swarm: its robots sense only each other (``world.sensing.candidates``
   over all robots of the seed, listed by robot index), and each tick applies the very law
   and integration of ``world.batch.BatchSim`` (``agents.controller.decide_batch`` with
   ``scenario.params()``, obstacle points from ``world.sensing``, p += v·dt). Start positions
   come from ``BatchSim``.
2. It must equal ``world.batch.simulate`` for each seed, bit for bit. ``simulate_many`` checks
   that on its first seed every time and falls back to the loop of ``simulate`` on a mismatch
   (and when ``batch.update_fraction`` < 1, a ``[sensor]`` model or ``batch.timing =
   "processes"``, whose per-robot draws and clocks it does not reproduce).
3. No I/O, no clock; all randomness is ``BatchSim``'s seeded generator.
4. Candidates are all pairs, O(S·n²) memory and time per tick: meant for the paper's small
   swarms (n up to ~100) over many seeds, not for one huge swarm (use ``world.batch``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from agents.controller import decide_batch
from protocol.errors import ConfigError, SimulationError
from world.batch import BatchSim, simulate
from world.runners import check_runner, tick_count
from world.scenario import Scenario
from world.sensing import candidates, obstacle_points
from world.sensor_model import SensorModel


def ensemble_runs(scenario: Scenario, seeds: Sequence[int], n: int | None,
                  duration: float | None) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The vectorised runs, unchecked (``simulate_many`` checks them against ``simulate``).

    Args:
        scenario: The scenario (``batch.update_fraction`` is ignored: every robot decides).
        seeds: One run per seed.
        n: Robots per run (default ``scenario.n``).
        duration: Simulated seconds (default ``scenario.duration``).

    Returns:
        ``(times (T,), positions (S, T, n, 2))``: every tick, tick 0 first.
    """
    sims = [BatchSim(scenario, int(s), n) for s in seeds]
    first = sims[0]
    pos = np.stack([s.positions for s in sims])              # (S, n, 2)
    S, N = pos.shape[:2]
    params, dt, sr = first.params, first.dt, first.sr
    obstacles, target = first.obstacles, first.target
    # Robot i of seed s proposes every robot of its own seed; ``candidates`` applies SR.
    rows = np.arange(S * N)
    index = (rows // N * N)[:, None] + np.arange(N)[None, :]
    ticks = tick_count(scenario, duration)
    history = np.empty((ticks + 1, S, N, 2))
    history[0] = pos
    for k in range(1, ticks + 1):
        flat = pos.reshape(S * N, 2)
        found = candidates(flat, rows, index, sr)              # [s·N + i, j] = p_j - p_i
        if len(obstacles):
            obs_pts, obs_ok = obstacle_points(flat, obstacles, sr)
        else:
            obs_pts, obs_ok = np.zeros((S * N, 0, 2)), np.zeros((S * N, 0), bool)
        tgt = None if target is None else target[None, :] - flat
        dec = decide_batch(found.rel, found.valid, obs_pts, obs_ok, tgt, params)
        new = flat + dec.velocity * dt
        if not np.isfinite(new).all():
            raise SimulationError(f"{scenario.name}: tick {k - 1}: a position became non-finite")
        pos = new.reshape(S, N, 2)
        history[k] = pos
    times = np.arange(ticks + 1, dtype=np.float64) * dt
    return times, np.moveaxis(history, 1, 0)


@dataclass(frozen=True)
class Ensemble:
    """Runs of one scenario for many seeds.

    Attributes:
        times: Shape ``(T,)``, s.
        positions: Shape ``(S, T, n, 2)``, units, one run per seed.
        looped: True when the runs were made one by one with ``simulate`` (the ensemble was
            not applicable, or differed from ``simulate`` on the first seed).
    """

    times: NDArray[np.float64]
    positions: NDArray[np.float64]
    looped: bool

    @property
    def note(self) -> str:
        return " (ran seed by seed: the ensemble differed from simulate)" if self.looped else ""


def simulate_many(scenario: Scenario, seeds: Sequence[int], *, n: int | None = None,
                  duration: float | None = None) -> Ensemble:
    """Independent runs of one scenario for many seeds, as one vectorised ensemble.

    Equal, bit for bit, to ``world.batch.simulate(scenario, seed, n=n, duration=duration)`` for
    each seed (checked on the first seed; on a mismatch, with ``batch.update_fraction`` < 1, or
    for a law other than TFA, it loops over ``simulate`` instead).
    """
    if not seeds:
        raise ConfigError("simulate_many needs at least one seed")
    check_runner(scenario, "batch")
    vectorised = (scenario.batch.update_fraction >= 1.0 and scenario.batch.timing == "sync"
                  and SensorModel(**dataclasses.asdict(scenario.sensor)).ideal
                  and scenario.controller().spec.pair_only)  # the baselines need velocities
    if vectorised:
        times, pos = ensemble_runs(scenario, seeds, n, duration)
        ref = simulate(scenario, int(seeds[0]), n=n, duration=duration)
        if np.array_equal(ref.times, times) and np.array_equal(ref.positions, pos[0]):
            return Ensemble(times, pos, looped=False)
    runs = [simulate(scenario, int(s), n=n, duration=duration) for s in seeds]
    return Ensemble(runs[0].times, np.stack([r.positions for r in runs]), looped=vectorised)
