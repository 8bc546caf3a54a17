"""Animations of a recording in the style of the paper's figures (GIF, or MP4 with ffmpeg).

Rules:
1. Pure part: ``load_track`` turns the recorded WorldStates into a ``Track`` (one row per robot
   id ever seen, NaN where a robot is absent), ``frame_indices`` picks the state shown in each
   frame, ``frame_metrics`` computes the overlay. The shell draws with matplotlib's object API
   (no pyplot, an Agg canvas, the static background blitted) and writes GIFs with Pillow,
   streaming frames (memory stays flat however long the run), MP4s with matplotlib's
   ``FFMpegWriter`` when ffmpeg is on PATH.
2. Paper conventions (as ``deploy.view.plots``): robots as notched arrowheads along their motion,
   thin trails of the last ``trail`` seconds, obstacles as grey discs with the safety margin
   dashed, the target as a star; dead robots (agent gone) hollow. The light lines are each
   robot's edges to its (s1, s2) as the scenario's law selects them (``world.metrics``, as in
   ``tfa report``), the edges the overlay's "within 5% of d_u" counts; aggregations are
   ``tfa report``'s: those edges plus contacts closer than ``DEFAULT_LINK``·d_u.
3. Time: frame k shows the last state with ``t <= t0 + k·speed/fps`` (world time), and the
   last frame shows the last state; a run too long for ``max_frames`` is sped up, and the
   command says so.
4. It needs the ``scenario`` metadata (SR, d_u, obstacles, target); a recording without
   WorldStates or without it is a ``RecordingError``.
5. Outputs are written as their partial file and renamed into place once finished
   (``deploy.recording.output``): an existing output is replaced atomically.
"""

from __future__ import annotations

import math
import shutil
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib import animation
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection, PolyCollection
from matplotlib.figure import Figure
from numpy.typing import NDArray
from PIL import Image

from agents.controller import Params
from deploy.recording.mcap_io import RecordedMessage, iter_messages, read_metadata, read_scenario
from deploy.recording.output import atomic_output
from deploy.view.plots import Geometry, Trace, draw_scene, extent
from protocol.errors import ConfigError, ProtocolError, RecordingError
from protocol.messages import WorldState
from world import metrics
from world.scenario import Scenario

ROBOT = "#1f77b4"
FORMATS = (".gif", ".mp4")


@dataclass(frozen=True)
class Track:
    """Every recorded WorldState, aligned by robot id.

    Attributes:
        times: Shape ``(T,)``, world time, s (non-decreasing).
        ids: Shape ``(n,)``, every robot id seen, sorted.
        pos: Shape ``(T, n, 2)``, world frame, units; NaN where a robot is absent.
        vel: Shape ``(T, n, 2)``, units/s; NaN where absent.
        alive: Shape ``(T, n)``, bool; False where absent or dead.
    """

    times: NDArray[np.float64]
    ids: NDArray[np.int64]
    pos: NDArray[np.float64]
    vel: NDArray[np.float64]
    alive: NDArray[np.bool_]


@dataclass(frozen=True)
class Overlay:
    """The numbers written on a frame."""

    t: float
    n: int
    edges_within: float
    aggregations: int


def load_track(messages: Iterable[RecordedMessage]) -> Track:
    """Aligns the decodable WorldStates of a recording (rule 1); empty when there are none."""
    states = []
    for msg in messages:
        if msg.tfa_type != "world_state":
            continue
        try:
            states.append(WorldState.decode(msg.data))
        except ProtocolError:
            continue
    states.sort(key=lambda s: s.t)
    ids = np.unique(np.concatenate([s.ids for s in states])) if states else np.zeros(0, int)
    T, n = len(states), len(ids)
    pos = np.full((T, n, 2), np.nan)
    vel = np.full((T, n, 2), np.nan)
    alive = np.zeros((T, n), dtype=bool)
    for k, s in enumerate(states):
        col = np.searchsorted(ids, s.ids)
        pos[k, col] = s.pos
        vel[k, col] = s.vel
        alive[k, col] = s.alive
    return Track(times=np.array([s.t for s in states], dtype=np.float64),
                 ids=ids.astype(np.int64), pos=pos, vel=vel, alive=alive)


def frame_indices(times: NDArray[np.float64], fps: float, speed: float) -> NDArray[np.intp]:
    """Index of the state shown in each frame (rule 3).

    Args:
        times: Shape ``(T,)``, non-decreasing, s.
        fps: Frames per second of the animation (> 0).
        speed: Recorded seconds per animation second (> 0).

    Returns:
        Shape ``(F,)``: frames at ``t0 + k·speed/fps`` up to the last state, plus one frame of
        the last state when that grid misses it, so an animation always ends on the run's end.
    """
    if not len(times):
        return np.zeros(0, dtype=np.intp)
    span = float(times[-1] - times[0])
    count = math.floor(span * fps / speed + 1e-9) + 1
    at = times[0] + np.arange(count) * (speed / fps)
    idx: NDArray[np.intp] = np.maximum(np.searchsorted(times, at + 1e-9, side="right") - 1,
                                       0).astype(np.intp)
    if idx[-1] != len(times) - 1:
        idx = np.append(idx, np.intp(len(times) - 1))
    return idx


def fit_frames(times: NDArray[np.float64], fps: float, speed: float,
               max_frames: int) -> tuple[float, NDArray[np.intp]]:
    """``(speed, frame_indices)`` of an animation of at most ``max_frames`` (>= 2) frames
    (rule 3): ``speed`` itself when its frames fit, else faster until they do."""
    frames = frame_indices(times, fps, speed)
    while len(frames) > max_frames:  # ends: a huge speed leaves the first and last
        speed = speed * (len(frames) + 1) / max_frames
        frames = frame_indices(times, fps, speed)
    return speed, frames


def state_at(times: NDArray[np.float64], t: float) -> int:
    """The index of the last state at or before ``t`` (the first state before it starts)."""
    return int(np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 1))


def frame_metrics(pos: NDArray[np.float64], sr: float, d_u: float, t: float,
                  tol: float = metrics.DEFAULT_TOL, params: Params | None = None,
                  target: NDArray[np.float64] | None = None
                  ) -> tuple[Overlay, NDArray[np.intp]]:
    """The overlay numbers and the drawn edges of one frame (rule 2).

    Args:
        pos: Shape ``(n, 2)``; non-finite rows are absent robots.
        sr: Sensing range; d_u: desired side; t: time shown, s; tol: relative tolerance.
        params, target: The law whose selected edges are drawn and counted (``tfa report``'s).

    Returns:
        ``(overlay, edges)``; edges has shape ``(e, 2)``, rows into the finite positions.
    """
    live = pos[np.isfinite(pos).all(axis=1)]
    i1, i2 = metrics.select_neighbours(live, sr, params=params, target=target)
    edges = metrics.edge_pairs(i1, i2)
    frac = metrics.edge_fraction_within(live, i1, i2, d_u, tol)
    aggs = metrics.count_aggregations(live, metrics.DEFAULT_LINK * d_u, edges)
    return Overlay(t=t, n=len(live), edges_within=frac, aggregations=aggs), edges


def overlay_text(o: Overlay, tol: float = metrics.DEFAULT_TOL) -> str:
    frac = "-" if math.isnan(o.edges_within) else f"{100 * o.edges_within:.0f}%"
    return (f"t = {o.t:6.1f} s    robots {o.n}    edges within {100 * tol:g}% of d_u: {frac}"
            f"    aggregations: {o.aggregations}")


def _arrowheads(pts: NDArray[np.float64], heading: NDArray[np.float64],
                size: float) -> NDArray[np.float64]:
    """Notched arrowheads centred on each point, shape ``(n, 4, 2)``."""
    shape = np.array([[0.6, 0.0], [-0.4, 0.38], [-0.18, 0.0], [-0.4, -0.38]]) * size
    c, s = heading[:, 0], heading[:, 1]
    x = shape[None, :, 0] * c[:, None] - shape[None, :, 1] * s[:, None]
    y = shape[None, :, 0] * s[:, None] + shape[None, :, 1] * c[:, None]
    return np.stack([x, y], axis=-1) + pts[:, None, :]


def headings(track: Track) -> NDArray[np.float64]:
    """Unit heading per frame and robot, shape ``(T, n, 2)``: the velocity, or the last one."""
    vel = np.nan_to_num(track.vel)
    speed = np.hypot(vel[..., 0], vel[..., 1])
    out = np.zeros_like(vel)
    last = np.tile(np.array([1.0, 0.0]), (vel.shape[1], 1))
    for k in range(len(vel)):
        moving = speed[k] > 1e-9
        last = np.where(moving[:, None], vel[k] / np.where(moving, speed[k], 1.0)[:, None], last)
        out[k] = last
    return out


class Renderer:
    """Draws the frames of one recording onto one figure, blitting what moves.

    The static part (axes, ticks, obstacles, target) is drawn once; each frame restores it and
    draws only the trails, edges, robots and overlay.

    Args:
        track: The recorded states.
        scenario: Its scenario (geometry, SR, d_u).
        title: The figure title.
        trail: Seconds of trail behind each robot.
        dpi: Resolution; the figure is 8 inches wide.
    """

    def __init__(self, track: Track, scenario: Scenario, title: str, trail: float = 5.0,
                 dpi: int = 100) -> None:
        self.track = track
        self.geo = Geometry.of(scenario)
        self.trail = trail
        self.dpi = dpi
        self.heads = headings(track)
        lo, hi = extent(Trace(label="", times=track.times, positions=track.pos,
                              geometry=self.geo))
        aspect = float((hi[1] - lo[1]) / (hi[0] - lo[0]))
        height = float(np.clip(8.0 * aspect, 3.0, 9.0)) + 0.6
        height = 2 * round(height * dpi / 2) / dpi  # even pixel sizes, as H.264 needs
        self.fig = Figure(figsize=(8.0, height), dpi=dpi, layout="constrained")
        self.canvas = FigureCanvasAgg(self.fig)
        ax = self.ax = self.fig.add_subplot()
        draw_scene(ax, self.geo)
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel("x (units)")
        ax.set_ylabel("y (units)")
        ax.grid(True, lw=0.3, alpha=0.5)
        ax.set_title(title, fontsize=10)
        self.size = min(0.022 * float(max(hi - lo)), 0.6 * self.geo.d_u)
        self.trails = LineCollection([], colors=ROBOT, linewidths=0.6, alpha=0.55, zorder=3)
        self.edges = LineCollection([], colors="0.45", linewidths=0.7, alpha=0.7, zorder=3.5)
        self.robots = PolyCollection([], edgecolors="k", linewidths=0.4, zorder=6)
        for coll in (self.trails, self.edges, self.robots):
            ax.add_collection(coll)
        self.text = ax.text(0.01, 0.99, "", transform=ax.transAxes, va="top", ha="left",
                            fontsize=8.5, family="monospace", zorder=8,
                            bbox={"boxstyle": "round,pad=0.3", "fc": "white", "ec": "0.6",
                                  "alpha": 0.85})
        self._moving = (self.trails, self.edges, self.robots, self.text)
        self._background = None

    @property
    def size_px(self) -> tuple[int, int]:
        """Frame width and height in pixels."""
        w, h = self.canvas.get_width_height()
        return int(w), int(h)

    def _prepare(self) -> None:
        """Lays out once, then keeps the static background for blitting."""
        if self._background is not None:
            return
        self.canvas.draw()  # the constrained layout, with the moving artists in place
        self.fig.set_layout_engine("none")
        for artist in self._moving:
            artist.set_animated(True)
        self.canvas.draw()
        self._background = self.canvas.copy_from_bbox(self.fig.bbox)

    def frame(self, k: int) -> tuple[Overlay, NDArray[np.uint8]]:
        """Draws state ``k``; returns its overlay and the RGBA pixels, shape ``(h, w, 4)``.

        The pixel array is a view of the canvas: copy it before drawing the next frame.
        """
        tr = self.track
        pos = tr.pos[k]
        present = np.isfinite(pos).all(axis=1)
        overlay, edges = frame_metrics(pos, self.geo.sr, self.geo.d_u, float(tr.times[k]),
                                       params=self.geo.params, target=self.geo.target)
        live = pos[present]
        self.edges.set_segments(list(np.stack([live[edges[:, 0]], live[edges[:, 1]]], axis=1))
                                if len(edges) else [])
        first = int(np.searchsorted(tr.times, tr.times[k] - self.trail, side="left"))
        window = tr.pos[first:k + 1]
        self.trails.set_segments([window[:, j][np.isfinite(window[:, j]).all(axis=1)]
                                  for j in np.flatnonzero(present)])
        self.robots.set_verts(list(_arrowheads(live, self.heads[k][present], self.size)))
        alive = tr.alive[k][present]
        self.robots.set_facecolor([ROBOT if a else "white" for a in alive])
        self.text.set_text(overlay_text(overlay))
        self._prepare()
        self.canvas.restore_region(self._background)
        for artist in self._moving:
            self.ax.draw_artist(artist)
        return overlay, np.asarray(self.canvas.buffer_rgba())

    def save_png(self, k: int, path: Path) -> Overlay:
        """Saves state ``k`` as a PNG exactly as it appears in the animation."""
        overlay, rgba = self.frame(k)
        with atomic_output(path) as part:
            Image.fromarray(rgba).save(part, format="PNG")
        return overlay


def load(path: str | Path) -> tuple[Track, Scenario, str]:
    """The track, scenario and a title of a recording (rule 4)."""
    meta = read_metadata(path)
    scenario = read_scenario(path, meta, why="cannot draw it")
    track = load_track(iter_messages(path, types=("world_state",)))
    if not len(track.times):
        raise RecordingError(f"{path} holds no world_state messages to draw")
    run = meta.get("run", {})
    seed = meta.get("scenario", {}).get("seed", "")
    title = f"{scenario.name} ({run.get('source', 'run')}, seed {seed or '-'}): {Path(path).name}"
    return track, scenario, title


def check_format(out: Path) -> str:
    """``"gif"`` or ``"mp4"`` for ``out``.

    Raises:
        ConfigError: for another suffix, or ``.mp4`` without ffmpeg on PATH.
    """
    suffix = out.suffix.lower()
    if suffix == ".gif":
        return "gif"
    if suffix == ".mp4":
        if shutil.which("ffmpeg") is None:
            raise ConfigError(f"{out}: MP4 needs ffmpeg on PATH (e.g. apt-get install ffmpeg); "
                              f"write a .gif instead, which needs nothing more")
        return "mp4"
    raise ConfigError(f"{out}: unknown animation format {suffix or '(none)'!r}; use "
                      f"{' or '.join(FORMATS)}")


class _CanvasFFMpegWriter(animation.FFMpegWriter):
    """matplotlib's FFMpegWriter fed with the blitted canvas instead of a full redraw."""

    def grab_frame(self, **savefig_kwargs: object) -> None:
        # matplotlib's own pipe to ffmpeg (private, untyped) and the Agg canvas's pixels.
        self._proc.stdin.write(self.fig.canvas.buffer_rgba())  # type: ignore[attr-defined]


def render(renderer: Renderer, frames: NDArray[np.intp], out: Path, fps: float,
           progress: Callable[[int], None] | None = None) -> Overlay:
    """Writes the animation (GIF with Pillow, streamed; MP4 with ffmpeg); returns the last
    frame's overlay.

    Raises:
        ConfigError: for an unknown format or MP4 without ffmpeg.
    """
    kind = check_format(out)
    if not len(frames):
        raise RecordingError("no frame to draw")
    last: list[Overlay] = []

    def pictures() -> Iterator[Image.Image]:
        for done, k in enumerate(frames, start=1):
            overlay, rgba = renderer.frame(int(k))
            last[:] = [overlay]
            if progress is not None:
                progress(done)
            yield Image.fromarray(rgba).convert("RGB")

    with atomic_output(out) as part:  # an existing `out` stays until the new one is done
        if kind == "gif":
            stream = pictures()
            first = next(stream)
            first.save(part, format="GIF", save_all=True, append_images=stream,
                       duration=round(1000 / fps), loop=0, optimize=False)
        else:
            # A fractional rate is fine: matplotlib hands ffmpeg str(fps) (its stubs say int).
            writer = _CanvasFFMpegWriter(fps=fps, codec="libx264",  # type: ignore[arg-type]
                                         extra_args=["-pix_fmt", "yuv420p"])
            with writer.saving(renderer.fig, str(part), renderer.dpi):
                for done, k in enumerate(frames, start=1):
                    last[:] = [renderer.frame(int(k))[0]]
                    writer.grab_frame()
                    if progress is not None:
                        progress(done)
    return last[0]
