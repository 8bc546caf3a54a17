"""The paper's experiments and their checks: what ``tfa reproduce`` runs, draws and writes.

Rules:
1. Runs with ``world.batch`` and ``world.ensemble``, measures with ``world.metrics``, draws with
   ``deploy.view.plots``. ``reproduce_figure`` writes ``DIR/<fig>.png``; ``write_checks`` writes
   ``DIR/checks.md``; the check functions (``check_fig3``, ``check_small_swarms``,
   ``check_fig6``, ``check_flocking``, ``check_safe``) are the same ones
   ``tests/test_reproduction.py`` runs, sized down.
5. ``safe`` is not a figure of the paper: it checks the safe variants of fig9b and fig10b and
   the shipped flock20 (bodies and ``agents.safety``; ``deploy.analysis.safe_variants``).
2. Many seeds of one scenario run as one ensemble (``world.ensemble.simulate_many``), bit for
   bit the loop of independent ``world.batch.simulate`` runs (checked on every ensemble).
3. Seeds are given by the caller: same seeds, same checks.md, bit for bit.
4. Checks never bend to pass: a failing check is kept as FAIL with its measured value (and,
   for flocking, a figure of its first failing seed).
"""

from __future__ import annotations

import collections
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from deploy.analysis import safe_variants
from deploy.analysis.report import summarise, trace
from deploy.recording.output import write_text
from deploy.view import plots
from protocol.errors import ConfigError
from world import metrics
from world.batch import simulate
from world.ensemble import simulate_many
from world.scenario import load

FIGURES = ("fig3", "fig4", "fig5", "fig6", "fig7", "fig9a", "fig9b", "fig10a", "fig10b",
           "safe")
#: What ``safe`` checks: the safe variants of these figures, and the shipped flock20.
SAFE_CHECKS = ("fig9b", "fig10b", "flock20")
FLOCKING = ("fig7", "fig9a", "fig9b", "fig10a", "fig10b")
FIG3_STARTS = ("fig3a", "fig3b", "fig3c", "fig3d")
FIG3_BAND = 0.02     # the check's ±2% of d_u
FIG3_END = 10.0      # s: the "end" over which the oscillation amplitude is measured
SMALL_SHARE = 0.95   # one aggregation in at least this share of seeds

Tick = Callable[[int], None]


@dataclass(frozen=True)
class Check:
    """One row of checks.md.

    Attributes:
        figure: The paper figure it belongs to.
        claim: What the paper claims, as checked.
        measured: The measured values, in words.
        passed: Whether the claim holds.
        command: The command that reproduces it.
        failing_seeds: Seeds that broke the claim (for a figure of the first one).
    """

    figure: str
    claim: str
    measured: str
    passed: bool
    command: str
    failing_seeds: tuple[int, ...] = ()


# -- checks ----------------------------------------------------------------------------------


def _side_stats(times: NDArray[np.float64], pos: NDArray[np.float64],
                d_u: float) -> tuple[float | None, float]:
    """(time the three sides enter ±2% for good, or None; max |side - d_u|/d_u at the end)."""
    err = np.abs(plots.side_lengths(pos) - d_u).max(axis=1) / d_u
    reached = metrics.time_to_converge(times, err <= FIG3_BAND, FIG3_END)
    return reached, float(err[times >= times[-1] - FIG3_END].max())


def fig3_runs(progress: Tick | None = None) -> dict[str, list[tuple[str, NDArray[np.float64],
                                                                         NDArray[np.float64]]]]:
    """Fig. 3's four starts under both speed models: model -> [(start, times, positions)]."""
    out: dict[str, list[tuple[str, NDArray[np.float64], NDArray[np.float64]]]] = {}
    for model in ("constant", "proportional"):
        out[model] = []
        for name in FIG3_STARTS:
            sc = load(name, [f'control.speed_model="{model}"'])
            run = simulate(sc, int(sc.scenario.seed))
            out[model].append((name, run.times, run.positions))
            if progress:
                progress(1)
    return out


def check_fig3(runs: dict[str, list[tuple[str, NDArray[np.float64], NDArray[np.float64]]]],
               d_u: float) -> list[Check]:
    """Constant speed: sides reach d_u ± 2% from all four starts; proportional: tighter."""
    checks = []
    for (name, t, pc), (_, tp, pp) in zip(runs["constant"], runs["proportional"], strict=True):
        reach_c, amp_c = _side_stats(t, pc, d_u)
        reach_p, amp_p = _side_stats(tp, pp, d_u)
        checks.append(Check(
            figure="fig3", claim=f"{name}: sides reach d_u ± 2% (constant speed) and settle "
                                 f"tighter with proportional speed",
            measured=(f"constant: within ±2% from t={_t(reach_c)}, end amplitude "
                      f"{amp_c:.3%} of d_u; proportional: from t={_t(reach_p)}, end amplitude "
                      f"{amp_p:.3%}"),
            passed=reach_c is not None and amp_c <= FIG3_BAND and amp_p < amp_c,
            command="tfa reproduce fig3 --out DIR"))
    return checks


def _t(value: float | None) -> str:
    return "never" if value is None else f"{value:.1f} s"


def check_small_swarms(seeds: Sequence[int], settings: Sequence[str] = ("fig4", "fig5"),
                       sizes: Sequence[int] = (3, 4, 5),
                       progress: Tick | None = None) -> list[Check]:
    """n = 3, 4, 5 under the fig4 and fig5 settings: one aggregation in >= 95% of seeds."""
    checks = []
    for name in settings:
        sc = load(name)
        for n in sizes:
            ens = simulate_many(sc, seeds, n=n)
            counts = [metrics.aggregations(p[-1], sc.swarm.sr, sc.swarm.d_u)
                      for p in ens.positions]
            share = float(np.mean(np.array(counts) == 1))
            bad = [int(s) for s, c in zip(seeds, counts, strict=True) if c != 1]
            checks.append(Check(
                figure=name, claim=f"n={n} ({name} settings): one aggregation in ≥ 95% of seeds",
                measured=(f"{share:.0%} of {len(seeds)} seeds"
                          + (f"; not one: seeds {bad[:8]}" if bad else "") + ens.note),
                passed=share >= SMALL_SHARE,
                command=f"tfa reproduce {name} --out DIR --seeds {len(seeds)}"))
            if progress:
                progress(len(seeds))
    return checks


def fig6_counts(seeds: Sequence[int], progress: Tick | None = None) -> list[int]:
    """Final number of aggregations of fig6 (n = 10) for each seed."""
    sc = load("fig6")
    ens = simulate_many(sc, seeds)
    if progress:
        progress(len(seeds))
    return [metrics.aggregations(p[-1], sc.swarm.sr, sc.swarm.d_u) for p in ens.positions]


def check_fig6(seeds: Sequence[int], counts: Sequence[int], n: int = 10) -> Check:
    """The number of aggregations lies in 1..floor(n/3) for every seed."""
    hist = collections.Counter(counts)
    ok = all(1 <= c <= n // 3 for c in counts)
    return Check(figure="fig6", claim=f"n={n}: aggregations always in 1..{n // 3}",
                 measured=(f"histogram over {len(seeds)} seeds: "
                           + ", ".join(f"{k}: {hist[k]}" for k in sorted(hist))),
                 passed=ok, command=f"tfa reproduce fig6 --out DIR --seeds {len(seeds)}")


def check_flocking(name: str, seeds: Sequence[int],
                   progress: Tick | None = None) -> Check:
    """The swarm's centroid reaches the target, and no robot ever enters a disc."""
    sc = load(name)
    geo = plots.Geometry.of(sc)
    ens = simulate_many(sc, seeds)
    times, pos = ens.times, ens.positions
    if progress:
        progress(len(seeds))
    if geo.target is None:
        raise ConfigError(f"{name} has no [target]; it is not a flocking scenario")
    reach_t, final_d, arrived = [], [], []
    for p in pos:
        dist = np.hypot(*(p.mean(axis=1) - geo.target).T)
        inside = np.flatnonzero(dist <= geo.reach_radius)
        reach_t.append(float(times[inside[0]]) if len(inside) else None)
        final_d.append(float(dist[-1]))
        arrived.append(float(np.mean(np.hypot(*(p[-1] - geo.target).T) <= geo.reach_radius)))
    clearance = metrics.min_obstacle_clearance(pos, geo.obstacles)
    closest = min(metrics.min_pairwise_distance(f) for p in pos for f in p)
    reached = [t for t in reach_t if t is not None]
    missed = [int(s) for s, t in zip(seeds, reach_t, strict=True) if t is None]
    clear = "no obstacles" if not len(geo.obstacles) else f"min clearance {clearance:.3g}"
    return Check(
        figure=name, claim=(f"{name}: centroid within {geo.reach_radius:g} of the target, "
                            f"no obstacle penetration"),
        measured=(f"reached in {len(reached)}/{len(seeds)} seeds"
                  + (f" (latest at {max(reached):.1f} s)" if reached else "")
                  + (f", missed: seeds {missed[:8]}" if missed else "")
                  + f"; final centroid distance ≤ {max(final_d):.2f}; robots within the "
                    f"radius at the end: ≥ {min(arrived):.0%}; {clear}; closest two robots "
                    f"came {closest:.3g} (d_u = {geo.d_u:g}, not checked)" + ens.note),
        passed=not missed and clearance > 0.0,
        command=f"tfa reproduce {name} --out DIR --flock-seeds {len(seeds)}",
        failing_seeds=tuple(missed) or tuple(
            int(s) for s, p in zip(seeds, pos, strict=True)
            if metrics.min_obstacle_clearance(p, geo.obstacles) <= 0.0))


def check_safe(name: str, seeds: Sequence[int], progress: Tick | None = None) -> Check:
    """A safe variant (``safe_variants.SAFE``) or flock20 keeps its bodies apart and arrives."""
    claim, measured, passed, failing = safe_variants.check_rows(name, seeds, progress)
    return Check(figure=f"{name} (safe)", claim=claim, measured=measured, passed=passed,
                 command=f"tfa reproduce safe --out DIR --flock-seeds {len(seeds)}",
                 failing_seeds=failing)


# -- figures ---------------------------------------------------------------------------------


def run_trace(name: str, seed: int | None = None, label: str | None = None) -> plots.Trace:
    """One run of a shipped scenario (its own seed by default) as a figure trace."""
    sc = load(name)
    seed = int(sc.scenario.seed) if seed is None else int(seed)
    run = simulate(sc, seed)
    summary, c = summarise(run.times, run.positions, sc)
    return trace(label or f"{name} (seed {seed})", run.times, run.positions, sc, summary, c)


def write_checks(out: Path, checks: Sequence[Check], argv: str) -> Path:
    """Writes ``checks.md``: the table of checks with measured values and commands."""
    lines = ["# Reproduction checks", "", f"Produced by `{argv}`.", "",
             "| figure | claim | measured | result | reproduce |",
             "|---|---|---|---|---|"]
    for c in checks:
        cells = [c.figure, c.claim, c.measured, "PASS" if c.passed else "**FAIL**",
                 f"`{c.command.replace('DIR', str(out))}`"]
        lines.append("| " + " | ".join(x.replace("|", "\\|") for x in cells) + " |")
    passed = sum(c.passed for c in checks)
    lines += ["", f"{passed}/{len(checks)} checks pass.", "",
              "Aggregations, at the last tick: connected components of the graph of TFA "
              "neighbour pairs (one robot selected the other) and of robots closer than "
              f"{metrics.DEFAULT_LINK:g}·d_u (see world/metrics.py). Fig. 3 amplitude: "
              "max |side − d_u| / d_u over the last "
              f"{FIG3_END:g} s. Flocking: the centroid of the swarm within the scenario's "
              "target.reach_radius at some tick; clearance: distance to the nearest disc surface "
              "over every tick and robot (> 0: no penetration).", ""]
    path = out / "checks.md"
    write_text(path, "\n".join(lines))  # partial file, then renamed into place
    return path


def plan(figs: Sequence[str], k: int, kf: int) -> int:
    """The progress units ``reproduce_figure`` ticks for ``figs`` with ``k`` statistical and
    ``kf`` flocking seeds."""
    units = 0
    for fig in figs:
        units += {"fig3": 8, "fig4": 3 * k + 1, "fig5": 3 * k + 1, "fig6": k + 2,
                  "safe": len(SAFE_CHECKS) * kf + 1}.get(fig, kf + 1)
    return units


def reproduce_figure(fig: str, out: Path, seeds: list[int], fseeds: list[int],
                     tick: Tick) -> list[Check]:
    """Runs the checks of one figure and draws ``out/<fig>.png`` (and, for a failing flocking
    check, ``out/<fig>_fail_seed<seed>.png``).

    Args:
        fig: One of ``FIGURES``.
        out: The folder (it exists).
        seeds: Seeds of the statistical checks (n = 3..5, n = 10).
        fseeds: Seeds of a flocking check.
        tick: Called with progress units (``plan`` counts them).

    Returns:
        The figure's rows of checks.md.
    """
    checks: list[Check] = []
    if fig == "fig3":
        runs = fig3_runs(tick)
        d_u = float(load("fig3a").swarm.d_u)
        checks += check_fig3(runs, d_u)
        rows = [(model, panels) for model, panels in runs.items()]
        plots.save(plots.fig3_figure(rows, d_u, FIG3_BAND, FIG3_END), out / "fig3.png")
    elif fig in ("fig4", "fig5"):
        checks += check_small_swarms(seeds, (fig,), progress=tick)
        plots.save(plots.report_figure([run_trace(fig)]), out / f"{fig}.png")
        tick(1)
    elif fig == "fig6":
        counts = fig6_counts(seeds, tick)
        checks.append(check_fig6(seeds, counts))
        one = next((s for s, c in zip(seeds, counts, strict=True) if c == 1), seeds[0])
        most = seeds[int(np.argmax(counts))]
        traces = [run_trace("fig6", one, f"fig6 seed {one}: "
                            f"{counts[seeds.index(one)]} aggregation(s)")]
        if most != one:
            traces.append(run_trace("fig6", most, f"fig6 seed {most}: "
                                    f"{max(counts)} aggregations"))
        plots.save(plots.aggregation_figure(traces, counts, load("fig6").n),
                   out / "fig6.png")
        tick(2)
    elif fig == "safe":
        checks += [check_safe(name, fseeds, tick) for name in SAFE_CHECKS]
        plots.save(plots.report_figure([run_trace("flock20")]), out / "safe.png")
        tick(1)
    else:
        check = check_flocking(fig, fseeds, tick)
        checks.append(check)
        plots.save(plots.report_figure([run_trace(fig)]), out / f"{fig}.png")
        if check.failing_seeds:  # draw the first failure, for whoever investigates
            bad = check.failing_seeds[0]
            plots.save(plots.report_figure([run_trace(fig, bad)]),
                       out / f"{fig}_fail_seed{bad}.png")
        tick(1)
    return checks
