"""``tfa report run.mcap [more.mcap ...] [--json] [--png out.png]``: metrics of recordings.

Rules:
1. A thin shell over ``deploy.analysis.report`` (reads each recording and computes its
   metrics): it prints them (a rich table, or JSON); ``--png`` draws
   ``deploy.view.plots.report_figure``.
2. Works on any recording (``tfa sim`` or ``tfa spawn``); see ``deploy.analysis.report``.
3. User mistakes (missing file, not MCAP, no world_state, no scenario) raise ``RecordingError``
   or ``ConfigError``: one clear line, exit 2, no traceback.
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

from deploy.analysis import report
from deploy.view import plots
from world import metrics

HELP = "print the metrics of a recording and draw its trajectories"
EXAMPLE = ("  tfa report run.mcap\n  tfa report run.mcap --png run.png\n"
           "  tfa report a.mcap b.mcap --json\n"
           "\nswarm metrics (world.swarm_metrics; bodies of the scenario's body.radius r):\n"
           "  collisions      pairs closer than 2r: onsets counted, and the seconds during\n"
           "                  which at least one pair collides (points, r = 0, never collide)\n"
           "  safety          SwarmLab: 1 - colliding pairs / all pairs, per frame (mean, min)\n"
           "  min pair dist.  the closest two robots came, over every frame\n"
           "  order           SwarmLab: mean cos of the angle between the velocities of robots\n"
           "                  within SR (a robot alone counts 1; pairs at rest left out)\n"
           "  union           SwarmLab: (n - components) / (n - 1) of the within-SR graph\n"
           "  connectivity    SwarmLab: algebraic connectivity (lambda_2 of the Laplacian) / n\n"
           "  deviation       Olfati-Saber (2006): sum over i, j within 1.2 d_u of\n"
           "                  (|p_i - p_j| - d_u)^2 / (edges + 1), divided by d_u^2")

#: A progress bar is shown (on a terminal) from this many robot-frames of curves.
PROGRESS_FROM = 200_000


@contextmanager
def _progress(name: str, frames: int, robots: int) -> Iterator[Callable[[int], None]]:
    """A transient progress bar on stderr over ``frames`` curve frames; yields its tick."""
    from rich.console import Console
    from rich.progress import Progress

    console = Console(stderr=True)
    with Progress(console=console, transient=True,
                  disable=not console.is_terminal or frames * robots < PROGRESS_FROM) as bar:
        task = bar.add_task(f"metrics of {name}", total=frames)
        yield lambda _k: bar.advance(task)


def _json_value(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


ROWS: tuple[tuple[str, str, str], ...] = (
    ("scenario", "scenario", "{}"), ("source", "source", "{}"), ("seed", "seed", "{}"),
    ("robots", "robots", "{}"), ("frames", "frames", "{}"),
    ("duration (s)", "duration_s", "{:.2f}"),
    ("d_u / SR", "_du_sr", "{}"),
    ("final edges within tol", "final_edges_within_tol", "{:.1%}"),
    ("final mean side error", "final_mean_side_error", "{:.2%}"),
    ("final max side error", "final_max_side_error", "{:.2%}"),
    ("final max neighbour error", "final_neighbour_error", "{:.2%}"),
    ("final aggregations", "final_aggregations", "{}"),
    ("time to converge (s)", "time_to_converge_s", "{:.2f}"),
    ("body radius", "body_radius", "{:g}"),
    ("collisions (< 2·radius)", "collisions", "{}"),
    ("collision time (s)", "collision_time_s", "{:.2f}"),
    ("safety (SwarmLab) mean / min", "_safety", "{}"),
    ("min pair distance", "min_pair_distance", "{:.3f}"),
    ("order (SwarmLab) mean", "order_mean", "{:.3f}"),
    ("union (SwarmLab) final / min", "_union", "{}"),
    ("alg. connectivity / n final", "connectivity_final", "{:.4f}"),
    ("deviation energy / d_u² final", "deviation_energy_final", "{:.4f}"),
    ("min obstacle clearance", "min_obstacle_clearance", "{:.3f}"),
    ("penetration", "penetration", "{}"),
    ("final centroid→target", "final_target_distance", "{:.2f}"),
    ("reached target", "reached_target", "{}"),
)


def _cell(summary: dict[str, Any], key: str, fmt: str) -> str:
    if key == "_du_sr":
        return f"{summary['d_u']:g} / {summary['sr']:g}"
    if key in ("_safety", "_union"):
        name = key[1:]
        a, b = summary.get(f"{name}_mean", summary.get(f"{name}_final")), summary[f"{name}_min"]
        return "—" if a is None or b is None else f"{a:.4f} / {b:.4f}"
    if key not in summary:
        return "—"
    value = summary[key]
    if value is None:
        return "never" if key == "time_to_converge_s" else "—"
    if isinstance(value, float) and math.isnan(value):
        return "n/a"
    return fmt.format(value)


def print_table(summaries: list[dict[str, Any]], names: list[str]) -> None:
    """Prints the metrics as a rich table, one column per recording."""
    from rich.console import Console
    from rich.table import Table

    table = Table(title="tfa report", show_lines=False)
    table.add_column("metric", style="bold")
    for name in names:
        table.add_column(name, justify="right")
    for label, key, fmt in ROWS:
        table.add_row(label, *[_cell(s, key, fmt) for s in summaries])
    tol = summaries[0]["tol"]
    win = summaries[0]["window_s"]
    Console().print(table)
    Console().print(f"tol ±{tol:.0%} of d_u; converged = every robot's two neighbour distances "
                    f"within tol for the rest of the run (≥ {win:g} s); aggregations: "
                    f"components of TFA neighbour pairs and contacts ≤ "
                    f"{metrics.DEFAULT_LINK:g}·d_u. Swarm metrics: see tfa report --help.",
                    style="dim")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recordings", nargs="+", metavar="RUN.mcap", help="MCAP recordings")
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")
    parser.add_argument("--png", metavar="OUT.png", help="draw trajectories and convergence")
    parser.add_argument("--tol", type=float, default=metrics.DEFAULT_TOL,
                        help="relative spacing tolerance (default 0.05)")
    parser.add_argument("--window", type=float, default=metrics.DEFAULT_WINDOW,
                        help="seconds in tolerance to count as converged (default 5)")
    parser.add_argument("--stride", type=int, default=None,
                        help="evaluate curves every STRIDE frames (default: at most "
                             f"{report.MAX_CURVE_FRAMES} frames)")


def run(args: argparse.Namespace) -> int:
    from protocol.errors import ConfigError

    if not (0 < args.tol < 1):
        raise ConfigError(f"--tol must be in (0, 1), got {args.tol}")
    if not (math.isfinite(args.window) and args.window >= 0):
        raise ConfigError(f"--window must be >= 0, got {args.window}")
    if args.stride is not None and args.stride < 1:
        raise ConfigError(f"--stride must be >= 1, got {args.stride}")
    recs = [report.load_recording(p) for p in args.recordings]
    summaries, traces = [], []
    for rec in recs:
        frames = len(report.curve_frames(len(rec.times), args.stride))
        with _progress(rec.scenario.name, frames, rec.positions.shape[1]) as tick:
            summary, c = report.summarise(rec.times, rec.positions, rec.scenario, args.tol,
                                          args.window, args.stride, on_frame=tick,
                                          velocities=rec.velocities)
        summary = {"file": str(rec.path), "source": rec.source, "seed": rec.seed, **summary}
        summaries.append(summary)
        traces.append(report.trace(rec.label, rec.times, rec.positions, rec.scenario, summary, c))
    if args.json:
        doc = [{k: _json_value(v) for k, v in s.items()} for s in summaries]
        print(json.dumps(doc[0] if len(doc) == 1 else doc, indent=2))
    else:
        print_table(summaries, [r.path.name for r in recs])
    if args.png:
        out = plots.save(plots.report_figure(traces, args.tol), args.png)
        if not args.json:
            print(f"wrote {out}")
    return 0

