"""Laws side by side: one scenario, the same seeds, every law, one set of metrics.

Rules:
1. Each law runs the scenario with ``control.law`` set to it (``world.batch.simulate``, the
   law's own run: the TFA run of a seed is never reused under another name), on the same seeds,
   so the laws start from the same positions.
2. The metrics come from positions and velocities only (``world.swarm_metrics``: collisions,
   SwarmLab's safety, order and union, Olfati-Saber's deviation energy; ``world.lattice``;
   ``world.metrics``), computed the same way for every law as ``tfa report`` computes them
   (order and union on the SR graph, collisions at 2·body.radius on every tick); none uses a
   law's own neighbour selection.
3. Over seeds each metric is summarised by its median, min and max (``Spread``). Pure apart
   from the simulation it calls; it prints nothing (``deploy.commands.compare`` does).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from agents.laws import LAW_NAMES
from protocol.errors import ConfigError
from world import lattice, metrics, swarm_metrics
from world.batch import simulate
from world.scenario import Scenario, load

#: Curves are sampled every this many seconds of simulated time (at least every tick).
CURVE_EVERY = 0.5


@dataclass(frozen=True)
class RunMetrics:
    """The metrics of one run (rule 2).

    Attributes:
        reached: The centroid ends within the target's reach radius (None without a target).
        time_to_target: First time the centroid is within the reach radius, s (None: never).
        min_pair: Smallest distance between two robots over the run, in d_u.
        min_pair_late: The same after the first 10% of the run (the start is the same for
            every law, so this is where laws differ), in d_u.
        collisions: Collision onsets (pairs closer than 2·body.radius), every tick.
        collision_time: Seconds with at least one colliding pair.
        safety: SwarmLab's safety, mean over the run.
        order: SwarmLab's order, mean over the run (None: never a moving pair).
        union: SwarmLab's union at the end.
        deviation_energy: Olfati-Saber's deviation energy E/d_u² at the end.
        lattice_error: Final mean |d − d_u|/d_u over pairs closer than 1.2·d_u.
        lattice_fraction: Final fraction of those pairs within ±10% of d_u.
        final_speed: Mean speed over the last 10% of the run, units/s.
        times: Shape ``(T,)``, s, the curve instants.
        curves: Name -> shape ``(T,)`` values: ``target_distance`` (units), ``min_pair``
            (d_u), ``order``, ``deviation_energy``, ``lattice_fraction``, ``lattice_error``.
    """

    reached: bool | None
    time_to_target: float | None
    min_pair: float
    min_pair_late: float
    collisions: int
    collision_time: float
    safety: float | None
    order: float | None
    union: float
    deviation_energy: float
    lattice_error: float
    lattice_fraction: float
    final_speed: float
    times: NDArray[np.float64]
    curves: dict[str, NDArray[np.float64]]


#: The table's rows: (key, label, format); each is a field of ``RunMetrics``.
METRICS: tuple[tuple[str, str, str], ...] = (
    ("reached", "reached target", "{}"),
    ("time_to_target", "time to target (s)", "{:.1f}"),
    ("min_pair", "min pair distance (d_u)", "{:.3f}"),
    ("min_pair_late", "min pair after 10% of run (d_u)", "{:.3f}"),
    ("collisions", "collisions", "{:.0f}"),
    ("collision_time", "collision time (s)", "{:.1f}"),
    ("safety", "safety (mean)", "{:.4f}"),
    ("order", "order (mean)", "{:.2f}"),
    ("union", "union (final)", "{:.2f}"),
    ("deviation_energy", "deviation energy (final, /d_u²)", "{:.3f}"),
    ("lattice_error", "final lattice error", "{:.1%}"),
    ("lattice_fraction", "final pairs within ±10% d_u", "{:.0%}"),
    ("final_speed", "mean speed, last 10% (units/s)", "{:.3f}"),
)


def run_metrics(scenario: Scenario, times: NDArray[np.float64],
                positions: NDArray[np.float64], velocities: NDArray[np.float64]) -> RunMetrics:
    """The metrics of one run from its states (rule 2).

    Args:
        scenario: The scenario it ran (d_u, target, reach radius).
        times: Shape ``(T,)``, s.
        positions: Shape ``(T, n, 2)``, units.
        velocities: Shape ``(T, n, 2)``, units/s.
    """
    d_u = float(scenario.swarm.d_u)
    geo = scenario.geometry()
    dt = float(times[1] - times[0]) if len(times) > 1 else 1.0
    step = max(1, round(CURVE_EVERY / dt))
    frames = np.unique(np.r_[np.arange(0, len(times), step), len(times) - 1])
    dist = (np.full(len(times), np.nan) if geo.target is None else
            np.hypot(*(positions.mean(axis=1) - geo.target).T))
    near = np.array([metrics.min_pairwise_distance(p) for p in positions]) / d_u
    radius = float(scenario.body.radius)
    count, seconds = swarm_metrics.collisions(times, positions, radius)
    swarm = swarm_metrics.swarm_curves(times[frames], positions[frames], velocities[frames],
                                       radius, float(scenario.swarm.sr), d_u)
    figures = swarm_metrics.summary(swarm, count, seconds)
    curves = {"target_distance": dist[frames], "min_pair": near[frames],
              "order": swarm.order, "deviation_energy": swarm.deviation_energy,
              "lattice_fraction": np.array([lattice.lattice_fraction(positions[k], d_u)
                                            for k in frames]),
              "lattice_error": np.array([lattice.lattice_error(positions[k], d_u)
                                         for k in frames])}
    reached = time_to = None
    if geo.target is not None and geo.reach_radius is not None:
        inside = np.flatnonzero(dist <= geo.reach_radius)
        time_to = float(times[inside[0]]) if inside.size else None
        reached = bool(dist[-1] <= geo.reach_radius)
    tail = velocities[int(0.9 * len(times)):]
    return RunMetrics(reached=reached, time_to_target=time_to, min_pair=float(np.min(near)),
                      min_pair_late=float(np.min(near[len(times) // 10:])),
                      collisions=count, collision_time=seconds,
                      safety=_float(figures["safety_mean"]), order=_float(figures["order_mean"]),
                      union=float(swarm.union[-1]),
                      deviation_energy=float(swarm.deviation_energy[-1]),
                      lattice_error=lattice.lattice_error(positions[-1], d_u),
                      lattice_fraction=lattice.lattice_fraction(positions[-1], d_u),
                      final_speed=float(np.mean(np.hypot(*np.moveaxis(tail, -1, 0)))),
                      times=times[frames], curves=curves)


def _float(value: float | int | None) -> float | None:
    return None if value is None else float(value)


@dataclass(frozen=True)
class Spread:
    """A metric over seeds: median, min and max of the runs that have it, and how many do."""

    median: float | None
    low: float | None
    high: float | None
    count: int

    @classmethod
    def of(cls, values: Sequence[float | bool | None]) -> Spread:
        have = np.array([float(v) for v in values if v is not None], dtype=np.float64)
        have = have[np.isfinite(have)]
        if not have.size:
            return cls(None, None, None, 0)
        return cls(float(np.median(have)), float(have.min()), float(have.max()), int(have.size))


@dataclass(frozen=True)
class LawResult:
    """One law's runs: the scenario it ran and each seed's ``RunMetrics``."""

    law: str
    scenario: Scenario
    seeds: tuple[int, ...]
    runs: tuple[RunMetrics, ...]

    def spread(self, key: str) -> Spread:
        return Spread.of([getattr(r, key) for r in self.runs])


def check_laws(laws: Sequence[str]) -> tuple[str, ...]:
    """The laws, checked (rule 1).

    Raises:
        ConfigError: for an unknown law (naming the known ones) or none at all.
    """
    if not laws:
        raise ConfigError(f"--laws needs at least one law (known: {', '.join(LAW_NAMES)})")
    for law in laws:
        if law not in LAW_NAMES:
            raise ConfigError(f"unknown law {law!r} (known: {', '.join(LAW_NAMES)})")
    return tuple(dict.fromkeys(laws))


def compare(spec: str, laws: Sequence[str], seeds: Sequence[int],
            overrides: Sequence[str] = (), duration: float | None = None,
            on_run: Callable[[str, int], None] | None = None) -> list[LawResult]:
    """Runs every law on every seed of one scenario (rule 1).

    Args:
        spec: A scenario name or path.
        laws: Names in ``agents.laws.LAWS``.
        seeds: The seeds, the same for every law.
        overrides: ``--set`` overrides applied to every law's scenario.
        duration: Simulated seconds (default: the scenario's).
        on_run: Called with (law, seed) before each run (a progress line).

    Raises:
        ConfigError: unknown law, bad scenario or override.
    """
    out = []
    for law in check_laws(laws):
        scenario = load(spec, [*overrides, f"control.law={law!r}".replace("'", '"')])
        runs = []
        for seed in seeds:
            if on_run is not None:
                on_run(law, int(seed))
            run = simulate(scenario, int(seed), duration=duration)
            runs.append(run_metrics(scenario, run.times, run.positions, run.velocities))
        out.append(LawResult(law=law, scenario=scenario, seeds=tuple(int(s) for s in seeds),
                             runs=tuple(runs)))
    return out
