"""The metrics of a recording: what ``tfa report`` prints and what a figure's title says.

Rules:
1. Reads the ``world_state`` channel and the ``scenario`` metadata of a recording
   (``deploy.recording.mcap_io``) and computes ``world.metrics`` (the formation) and
   ``world.swarm_metrics`` (collisions, SwarmLab's safety, order, union and connectivity,
   Olfati-Saber's deviation energy: one module for every law) on the positions and
   velocities; it prints nothing (``deploy.commands.report`` draws the table and the JSON).
2. Works on any recording (``tfa sim`` or ``tfa spawn``): nothing but positions, times and the
   scenario is used. Robots are matched across frames by id; a robot absent from a frame is NaN.
3. User mistakes (missing file, not MCAP, no world_state, no scenario) raise ``RecordingError``
   or ``ConfigError``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from deploy.recording.mcap_io import iter_messages, read_metadata, read_scenario
from deploy.view import plots
from protocol.errors import ProtocolError, RecordingError
from protocol.messages import WorldState
from world import metrics, swarm_metrics
from world.scenario import Scenario

#: Curves are evaluated on at most this many frames (evenly strided) unless a stride is given.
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
        velocities: Shape ``(T, n, 2)``, units/s, the world's applied velocities; NaN where
            absent.
    """

    path: Path
    scenario: Scenario
    seed: int | None
    source: str
    ids: NDArray[np.int64]
    times: NDArray[np.float64]
    positions: NDArray[np.float64]
    velocities: NDArray[np.float64] | None = None

    @property
    def label(self) -> str:
        """``<scenario> seed <seed>``, or the scenario's name when no seed was recorded."""
        if self.seed is None:
            return self.scenario.name
        return f"{self.scenario.name} seed {self.seed}"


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
    vel = np.full((len(frames), len(ids), 2), np.nan)
    for k, f in enumerate(frames):
        pos[k, np.searchsorted(ids, f.ids)] = f.pos
        vel[k, np.searchsorted(ids, f.ids)] = f.vel
    return Recording(path=p, scenario=scenario,
                     seed=int(seed_text) if seed_text.isdigit() else None,
                     source=meta.get("run", {}).get("source", ""), ids=ids,
                     times=np.array([f.t for f in frames]), positions=pos, velocities=vel)


def curve_step(n_frames: int, stride: int | None = None) -> int:
    """The stride curves are evaluated at: ``stride``, or None for at most ``MAX_CURVE_FRAMES``."""
    return stride or max(1, math.ceil(n_frames / MAX_CURVE_FRAMES))


def curve_frames(n_frames: int, stride: int | None = None) -> NDArray[np.int64]:
    """The frames curves are evaluated on: every ``curve_step``-th, and always the last."""
    step = curve_step(n_frames, stride)
    return np.unique(np.r_[np.arange(0, n_frames, step), n_frames - 1])


def summarise(times: NDArray[np.float64], positions: NDArray[np.float64], scenario: Scenario,
              tol: float = metrics.DEFAULT_TOL, window: float = metrics.DEFAULT_WINDOW,
              stride: int | None = None, on_frame: Callable[[int], None] | None = None,
              velocities: NDArray[np.float64] | None = None,
              ) -> tuple[dict[str, Any], metrics.Curves]:
    """The metrics of a run and its curves.

    Args:
        times: Shape ``(T,)``, s.
        positions: Shape ``(T, n, 2)``, units.
        scenario: Gives d_u, SR, obstacles and target.
        tol: Relative spacing tolerance.
        window: Seconds in tolerance needed to count as converged.
        stride: Evaluate curves every ``stride`` frames (the last frame always); None: auto.
        on_frame: Called after each of the ``curve_frames`` (a progress bar), or None.
        velocities: Shape ``(T, n, 2)``, units/s, for SwarmLab's order; None leaves it out.

    Returns:
        ``(summary, curves)``: a JSON-ready dict and the ``world.metrics.Curves``.
    """
    geo = plots.Geometry.of(scenario)
    T = len(times)
    frames = curve_frames(T, stride)
    # The edges measured are the ones the scenario's own law selects (flocking: SA_d).
    c = metrics.curves(times[frames], positions[frames], geo.sr, geo.d_u, geo.obstacles,
                       geo.target, tol, on_frame=on_frame, params=geo.params)
    final = metrics.frame_metrics(positions[-1], geo.sr, geo.d_u, geo.obstacles, geo.target, tol,
                                  params=geo.params)
    clearance = metrics.min_obstacle_clearance(positions, geo.obstacles)
    radius = float(scenario.body.radius)
    # Collisions on every frame (a stride could step over one); the curves on curve frames.
    count, seconds = swarm_metrics.collisions(times, positions, radius)
    swarm = swarm_metrics.swarm_curves(
        times[frames], positions[frames], None if velocities is None else velocities[frames],
        radius, geo.sr, geo.d_u)
    out: dict[str, Any] = {
        "scenario": scenario.name, "mode": scenario.scenario.mode, "robots": final.n,
        "frames": T, "duration_s": float(times[-1] - times[0]), "d_u": geo.d_u, "sr": geo.sr,
        "final_edges_within_tol": final.edges_within, "tol": tol,
        "final_mean_side_error": final.mean_side_error,
        "final_max_side_error": final.max_side_error,
        "final_neighbour_error": final.neighbour_error,
        "final_aggregations": final.aggregations,
        "time_to_converge_s": metrics.converged_at(c, tol, window), "window_s": window,
        "min_obstacle_clearance": None if not len(geo.obstacles) else clearance,
        "penetration": bool(len(geo.obstacles) and clearance <= 0.0),  # on or inside a disc
        "curve_stride": curve_step(T, stride),
        "body_radius": radius, **swarm_metrics.summary(swarm, count, seconds),
    }
    # The closest two robots ever came, over every frame (beside safety, whose mean hides it).
    out["min_pair_distance"] = min(metrics.min_pairwise_distance(p) for p in positions)
    if geo.target is not None:
        out["final_target_distance"] = final.target_distance
        out["reached_target"] = bool(final.target_distance <= geo.reach_radius)
    return out, c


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


def trace(label: str, times: NDArray[np.float64], positions: NDArray[np.float64],
          scenario: Scenario, summary: dict[str, Any], curves: metrics.Curves) -> plots.Trace:
    """A run as a figure trace (``deploy.view.plots``), titled with its ``subtitle``."""
    return plots.Trace(label=label, times=times, positions=positions,
                       geometry=plots.Geometry.of(scenario), curves=curves,
                       subtitle=subtitle(summary))
