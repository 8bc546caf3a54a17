"""``tfa report run.mcap [more.mcap ...] [--json] [--png out.png]``: metrics of recordings.

Rules:
1. A thin shell: it reads the ``world_state`` channel and the ``scenario`` metadata of each
   recording (``deploy.recording.mcap_io``), computes ``world.metrics`` on the positions and
   prints them (a rich table, or JSON); ``--png`` draws ``deploy.view.plots.report_figure``.
2. Works on any recording (``tfa sim`` or ``tfa spawn``): nothing but positions, times and the
   scenario is used. Robots are matched across frames by id; a robot absent from a frame is NaN.
3. User mistakes (missing file, not MCAP, no world_state, no scenario) raise ``RecordingError``
   or ``ConfigError``: one clear line, exit 2, no traceback.
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from deploy.recording.mcap_io import iter_messages, read_metadata, read_scenario
from deploy.view import plots
from protocol.errors import ProtocolError, RecordingError
from protocol.messages import WorldState
from world import metrics
from world.scenario import Scenario

HELP = "print the metrics of a recording and draw its trajectories"
EXAMPLE = ("  tfa report run.mcap\n  tfa report run.mcap --png run.png\n"
           "  tfa report a.mcap b.mcap --json")

#: Curves are evaluated on at most this many frames (evenly strided) unless --stride is given.
MAX_CURVE_FRAMES = 1500


@dataclass(frozen=True)
class Recording:
    """The positions of one recording.

    Attributes:
        path: The file.
        scenario: The scenario from its metadata.
        seed: The seed from its metadata (None if not recorded).
        source: ``sim`` or ``spawn`` (from the ``run`` metadata), or ``""``.
        ids: Shape ``(n,)``, robot ids (the union over frames, sorted).
        times: Shape ``(T,)``, world time, s.
        positions: Shape ``(T, n, 2)``, units; NaN where a robot is absent from a frame.
    """

    path: Path
    scenario: Scenario
    seed: int | None
    source: str
    ids: NDArray[np.int64]
    times: NDArray[np.float64]
    positions: NDArray[np.float64]


def load_recording(path: str | Path) -> Recording:
    """Reads the world states and scenario of a recording.

    Raises:
        RecordingError: missing or foreign file, no ``world_state`` messages, no scenario.
        ConfigError: the recorded scenario is not a valid scenario.
    """
    p = Path(path)
    meta = read_metadata(p)
    frames: list[WorldState] = []
    topic = None
    for k, msg in enumerate(iter_messages(p, types=["world_state"])):
        topic = msg.topic if topic is None else topic
        if msg.topic != topic:
            continue  # one swarm per report: the first world_state topic
        try:
            frames.append(WorldState.decode(msg.data))
        except ProtocolError as exc:
            raise RecordingError(f"{p}: world_state message {k} is invalid: {exc}") from None
    if not frames:
        raise RecordingError(f"{p} has no world_state messages (tfa_type 'world_state'); "
                             f"record a swarm with 'tfa sim' or 'tfa spawn --record'")
    scenario = read_scenario(p, meta)
    seed_text = meta["scenario"].get("seed", "")
    ids = np.unique(np.concatenate([f.ids for f in frames])).astype(np.int64)
    pos = np.full((len(frames), len(ids), 2), np.nan)
    for k, f in enumerate(frames):
        pos[k, np.searchsorted(ids, f.ids)] = f.pos
    return Recording(path=p, scenario=scenario,
                     seed=int(seed_text) if seed_text.isdigit() else None,
                     source=meta.get("run", {}).get("source", ""), ids=ids,
                     times=np.array([f.t for f in frames]), positions=pos)


def summarise(times: NDArray[np.float64], positions: NDArray[np.float64], scenario: Scenario,
              tol: float = metrics.DEFAULT_TOL, window: float = metrics.DEFAULT_WINDOW,
              stride: int | None = None) -> tuple[dict[str, Any], metrics.Curves]:
    """The metrics of a run and its curves.

    Args:
        times: Shape ``(T,)``, s.
        positions: Shape ``(T, n, 2)``, units.
        scenario: Gives d_u, SR, obstacles and target.
        tol: Relative spacing tolerance.
        window: Seconds in tolerance needed to count as converged.
        stride: Evaluate curves every ``stride`` frames (the last frame always); None: auto.

    Returns:
        ``(summary, curves)``: a JSON-ready dict and the ``world.metrics.Curves``.
    """
    geo = plots.Geometry.of(scenario)
    T = len(times)
    step = stride or max(1, math.ceil(T / MAX_CURVE_FRAMES))
    frames = np.unique(np.r_[np.arange(0, T, step), T - 1])
    from rich.console import Console
    from rich.progress import Progress

    console = Console(stderr=True)
    with Progress(console=console, transient=True,
                  disable=not console.is_terminal or len(frames) * positions.shape[1] < 200_000
                  ) as bar:
        task = bar.add_task(f"metrics of {scenario.name}", total=len(frames))
        c = metrics.curves(times[frames], positions[frames], geo.sr, geo.d_u, geo.obstacles,
                           geo.target, tol, on_frame=lambda _k: bar.advance(task))
    final = metrics.frame_metrics(positions[-1], geo.sr, geo.d_u, geo.obstacles, geo.target, tol)
    clearance = metrics.min_obstacle_clearance(positions, geo.obstacles)
    out: dict[str, Any] = {
        "scenario": scenario.name, "mode": scenario.scenario.mode, "robots": final.n,
        "frames": T, "duration_s": float(times[-1] - times[0]), "d_u": geo.d_u, "sr": geo.sr,
        "final_edges_within_tol": final.edges_within, "tol": tol,
        "final_mean_side_error": final.mean_side_error,
        "final_max_side_error": final.max_side_error,
        "final_neighbour_error": final.neighbour_error,
        "final_aggregations": final.aggregations,
        "time_to_converge_s": metrics.converged_at(c, tol, window), "window_s": window,
        "min_pair_distance": float(np.nanmin(c.min_distance)),
        "min_obstacle_clearance": None if not len(geo.obstacles) else clearance,
        "penetration": bool(len(geo.obstacles) and clearance <= 0.0),  # on or inside a disc
        "curve_stride": step,
    }
    if geo.target is not None:
        out["final_target_distance"] = final.target_distance
        out["reached_target"] = bool(final.target_distance <= geo.reach_radius)
    return out, c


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
    ("min pair distance", "min_pair_distance", "{:.3f}"),
    ("min obstacle clearance", "min_obstacle_clearance", "{:.3f}"),
    ("penetration", "penetration", "{}"),
    ("final centroid→target", "final_target_distance", "{:.2f}"),
    ("reached target", "reached_target", "{}"),
)


def _cell(summary: dict[str, Any], key: str, fmt: str) -> str:
    if key == "_du_sr":
        return f"{summary['d_u']:g} / {summary['sr']:g}"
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
                    f"{metrics.DEFAULT_LINK:g}·d_u.", style="dim")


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
                             f"{MAX_CURVE_FRAMES} frames)")


def run(args: argparse.Namespace) -> int:
    from protocol.errors import ConfigError

    if not (0 < args.tol < 1):
        raise ConfigError(f"--tol must be in (0, 1), got {args.tol}")
    if not (math.isfinite(args.window) and args.window >= 0):
        raise ConfigError(f"--window must be >= 0, got {args.window}")
    if args.stride is not None and args.stride < 1:
        raise ConfigError(f"--stride must be >= 1, got {args.stride}")
    recs = [load_recording(p) for p in args.recordings]
    summaries, traces = [], []
    for rec in recs:
        summary, c = summarise(rec.times, rec.positions, rec.scenario, args.tol, args.window,
                               args.stride)
        summary = {"file": str(rec.path), "source": rec.source, "seed": rec.seed, **summary}
        summaries.append(summary)
        label = f"{rec.scenario.name} seed {rec.seed}" if rec.seed is not None \
            else rec.scenario.name
        traces.append(plots.Trace(label=label, times=rec.times, positions=rec.positions,
                                  geometry=plots.Geometry.of(rec.scenario), curves=c,
                                  subtitle=subtitle(summary)))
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


def subtitle(summary: dict[str, Any]) -> str:
    """Key metrics for a figure title."""
    parts = [f"n={summary['robots']}"]
    e = summary["final_edges_within_tol"]
    if isinstance(e, float) and math.isfinite(e):
        parts.append(f"edges ±{summary['tol']:.0%}: {e:.0%}")
    parts.append(f"aggregations {summary['final_aggregations']}")
    if summary.get("min_obstacle_clearance") is not None:
        parts.append(f"min clearance {summary['min_obstacle_clearance']:.2f}")
    if "reached_target" in summary:
        parts.append("target reached" if summary["reached_target"] else "target not reached")
    return ", ".join(parts)
