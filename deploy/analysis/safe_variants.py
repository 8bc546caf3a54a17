"""Robots with bodies: the safe variants' checks in ``tfa reproduce`` and the off/on comparison.

Rules:
1. The figure scenarios keep the paper's behaviour (points, no safety); their *safe variants*
   are the same files with the overrides of ``SAFE`` (a body of radius 0.1·d_u and the
   barrier of ``agents.safety``). ``flock20`` ships safe (body, barrier, ``settle``).
2. Runs with ``world.ensemble.simulate_many`` (bit for bit ``world.batch.simulate``), measures
   with ``world.metrics`` and ``world.swarm_metrics``; prints nothing. Same seeds, same rows.
3. Checks never bend to pass: a failing check is a FAIL with its measured values.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from world import metrics, swarm_metrics
from world.ensemble import simulate_many
from world.scenario import Scenario, load

#: Overrides that give a figure scenario its safe variant. fig10b's 5×5 start box cannot hold
#: ten bodies 2.2 apart by random draws, so its variant starts in a 10×10 box.
SAFE: dict[str, tuple[str, ...]] = {
    "fig9b": ("body.radius=0.2", 'control.safety="barrier"', "control.safety_margin=0.05"),
    "fig10b": ("body.radius=1.0", 'control.safety="barrier"', "control.safety_margin=0.1",
               "swarm.box_size=[10.0, 10.0]"),
}
#: flock20's numbers (issue 11), over the last ``TAIL`` of the run.
TAIL = 0.1
MAX_REST_SPEED = 0.05      # mean speed / v_max
MIN_EDGES = 0.8            # share of TFA edges within ±5% of d_u

Tick = Callable[[int], None]


def variant(name: str, safety: bool) -> Scenario:
    """A scenario with or without safety: ``SAFE`` overrides (figures) or flock20 as shipped;
    without safety the same bodies and overrides with ``control.safety = "off"``."""
    over = list(SAFE.get(name, ()))
    if not safety:
        over.append('control.safety="off"')
    return load(name, over)


@dataclass(frozen=True)
class RunFigures:
    """What one run measured.

    Attributes:
        min_pair: Closest two robots over every tick, units.
        min_clearance: Closest approach to an obstacle's surface, units (inf without).
        collisions: Pair onsets closer than 2·radius, and their seconds.
        reach_time: First time the centroid is within the reach radius, s (None: never).
        final_distance: Centroid to target at the end, units.
        lattice_error: Final mean |side − d_u|/d_u of the robots' TFA triangles.
        rest_speed: Mean speed over the last ``TAIL`` of the run / v_max.
        rest_edges: Mean share of TFA edges within ±5% of d_u over the last ``TAIL``.
    """

    min_pair: float
    min_clearance: float
    collisions: tuple[int, float]
    reach_time: float | None
    final_distance: float
    lattice_error: float
    rest_speed: float
    rest_edges: float


def measure(sc: Scenario, times: NDArray[np.float64], pos: NDArray[np.float64]) -> RunFigures:
    """The figures of one run (``pos`` shape ``(T, n, 2)``)."""
    geo = sc.geometry()
    assert geo.target is not None and geo.reach_radius is not None
    params, sr, d_u = sc.params(), sc.swarm.sr, sc.swarm.d_u
    dist = np.hypot(*(pos.mean(axis=1) - geo.target).T)
    inside = np.flatnonzero(dist <= geo.reach_radius)
    tail = slice(int((1.0 - TAIL) * len(times)), None)
    speed = np.hypot(*np.diff(pos, axis=0).T).T / np.diff(times)[:, None]
    frames = pos[tail][::10]
    edges = [metrics.frame_metrics(p, sr, d_u, geo.obstacles, geo.target,
                                   params=params).edges_within for p in frames]
    final = metrics.frame_metrics(pos[-1], sr, d_u, geo.obstacles, geo.target, params=params)
    return RunFigures(
        min_pair=min(metrics.min_pairwise_distance(p) for p in pos),
        min_clearance=metrics.min_obstacle_clearance(pos, geo.obstacles),
        collisions=swarm_metrics.collisions(times, pos, sc.body.radius),
        reach_time=float(times[inside[0]]) if len(inside) else None,
        final_distance=float(dist[-1]), lattice_error=final.mean_side_error,
        rest_speed=float(speed[tail.start:].mean() / sc.control.v_max),
        rest_edges=float(np.mean(edges)))


def runs(name: str, safety: bool, seeds: Sequence[int]) -> list[RunFigures]:
    """``measure`` of every seed of a variant."""
    sc = variant(name, safety)
    ens = simulate_many(sc, seeds)
    return [measure(sc, ens.times, p) for p in ens.positions]


def keeps_bodies(sc: Scenario, figs: Sequence[RunFigures]) -> list[bool]:
    """Per run: no pair closer than 2·radius, no robot closer than radius to an obstacle."""
    r = sc.body.radius
    return [f.min_pair >= 2 * r and f.min_clearance >= r for f in figs]


def check_rows(name: str, seeds: Sequence[int], progress: Tick | None = None
               ) -> tuple[str, str, bool, tuple[int, ...]]:
    """``(claim, measured, passed, failing_seeds)`` of a safe variant (or of flock20)."""
    sc = variant(name, True)
    figs = runs(name, True, seeds)
    if progress:
        progress(len(seeds))
    r = sc.body.radius
    reach = sc.target.reach_radius if sc.target else float("nan")
    ok = keeps_bodies(sc, figs)
    reached = [f.reach_time is not None for f in figs]
    claim = (f"{name} with bodies (radius {r:g}) and safety on: no pair closer than 2·radius "
             f"at any tick, no robot closer than radius to an obstacle, centroid reaches "
             f"{reach:g} of the target")
    good = [a and b for a, b in zip(ok, reached, strict=True)]
    if name == "flock20":
        claim += (f" and ends there; last {TAIL:.0%} of the run: mean speed ≤ "
                  f"{MAX_REST_SPEED:.0%} v_max, ≥ {MIN_EDGES:.0%} of TFA edges within ±5% of d_u")
        good = [g and f.final_distance <= reach and f.rest_speed <= MAX_REST_SPEED
                and f.rest_edges >= MIN_EDGES for g, f in zip(good, figs, strict=True)]
    measured = (f"{sum(good)}/{len(seeds)} seeds pass; closest pair "
                f"{min(f.min_pair for f in figs) / (2 * r):.3f}·2r, closest obstacle "
                f"{min(f.min_clearance for f in figs) / r:.3f}·r, collisions "
                f"{sum(f.collisions[0] for f in figs)}")
    if name == "flock20":
        measured += (f"; rest speed ≤ {max(f.rest_speed for f in figs):.1%} v_max (median "
                     f"{np.median([f.rest_speed for f in figs]):.1%}), edges ≥ "
                     f"{min(f.rest_edges for f in figs):.0%}, final centroid distance ≤ "
                     f"{max(f.final_distance for f in figs):.1f}")
    failing = tuple(int(s) for s, g in zip(seeds, good, strict=True) if not g)
    return claim, measured, all(good), failing


def _median(values: list[float]) -> str:
    return f"{np.median(values):.3g}" if values else "—"


def comparison_table(seeds: Sequence[int],
                     names: Sequence[str] = ("fig9b", "fig10b", "flock20")) -> str:
    """A Markdown table, safety off against on, over ``seeds`` of each scenario."""
    lines = ["| scenario (body radius) | safety | min pair distance / 2r: median (worst) | "
             "collisions: runs with any, mean count, mean time (s) | time to reach the "
             "target (s): median (runs reached) | final lattice error: median |",
             "|---|---|---|---|---|---|"]
    for name in names:
        for safety in (False, True):
            sc = variant(name, safety)
            two_r = 2 * sc.body.radius
            figs = runs(name, safety, seeds)
            pair = [f.min_pair / two_r for f in figs]
            hit = [f.collisions for f in figs]
            reach = [f.reach_time for f in figs if f.reach_time is not None]
            lines.append(
                f"| {name} ({sc.body.radius:g}) | {'on' if safety else 'off'} | "
                f"{np.median(pair):.3f} ({min(pair):.3f}) | "
                f"{sum(c > 0 for c, _ in hit)}/{len(figs)}, "
                f"{np.mean([c for c, _ in hit]):.1f}, {np.mean([s for _, s in hit]):.2f} | "
                f"{_median(reach)} ({len(reach)}/{len(figs)}) | "
                f"{np.median([f.lattice_error for f in figs]):.2%} |")
    return "\n".join(lines)
