"""Figures in the style of the paper: trajectories, convergence curves, Fig. 3 side lengths.

Rules:
1. A thin shell over matplotlib's object API (``matplotlib.figure.Figure``, Agg canvas): no
   pyplot, no global state, no display, so it runs headless and in threads.
2. It draws what it is given (positions, times, metric curves from ``world.metrics``); it runs
   no simulation and reads no recording.
3. Paper conventions: each robot's path a thin line, a hollow dot where it started, an
   arrowhead where it ended (pointing along its last motion), obstacles as grey discs with the
   safety margin dashed, the target as a star, the final TFA triangles as light lines.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection, PolyCollection
from matplotlib.figure import Figure
from matplotlib.patches import Circle
from numpy.typing import ArrayLike, NDArray

from agents.controller import Params
from deploy.recording.output import atomic_output
from protocol.errors import ConfigError, RecordingError
from world import metrics
from world.scenario import Scenario

COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#17becf", "#7f7f7f")


@dataclass(frozen=True)
class Geometry:
    """The static scene of a run.

    Attributes:
        sr: Sensing range, units.
        d_u: Desired side length, units.
        margin: Obstacle safety margin d, units.
        obstacles: Shape ``(m, 3)``: ``(cx, cy, radius)``.
        target: Shape ``(2,)`` or None.
        reach_radius: Radius around the target that counts as reached, units.
        params: The law whose selected triangles are drawn; None: aggregation's.
    """

    sr: float
    d_u: float
    margin: float = 0.0
    obstacles: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 3)))
    target: NDArray[np.float64] | None = None
    reach_radius: float = 0.0
    params: Params | None = None

    @classmethod
    def of(cls, scenario: Scenario) -> Geometry:
        """The geometry of a scenario (``Scenario.geometry()``), with the law it runs."""
        geo = scenario.geometry()
        return cls(sr=scenario.swarm.sr, d_u=scenario.swarm.d_u, margin=scenario.control.margin,
                   obstacles=geo.obstacles, target=geo.target,
                   reach_radius=0.0 if geo.reach_radius is None else geo.reach_radius,
                   params=scenario.params())


@dataclass(frozen=True)
class Trace:
    """One run to draw.

    Attributes:
        label: Legend and title text (e.g. scenario and seed).
        times: Shape ``(T,)``, s.
        positions: Shape ``(T, n, 2)``, units (NaN rows: robot absent at that frame).
        geometry: The scene.
        curves: Its ``world.metrics.Curves`` (same or fewer frames), or None.
        subtitle: A second title line (key metrics).
    """

    label: str
    times: NDArray[np.float64]
    positions: NDArray[np.float64]
    geometry: Geometry
    curves: metrics.Curves | None = None
    subtitle: str = ""


def _last_headings(positions: NDArray[np.float64]) -> NDArray[np.float64]:
    """Unit heading of each robot's last motion, shape ``(n, 2)`` (north if it never moved)."""
    n = positions.shape[1]
    head = np.zeros((n, 2))
    for j in range(n):
        track = positions[:, j]
        track = track[np.isfinite(track).all(axis=1)]
        if len(track) < 2:
            head[j] = (0.0, 1.0)
            continue
        steps = np.diff(track, axis=0)
        moving = np.flatnonzero(np.hypot(*steps.T) > 1e-9)
        d = steps[moving[-1]] if len(moving) else np.array([0.0, 1.0])
        head[j] = d / np.hypot(*d)
    return head


def _arrowheads(tips: NDArray[np.float64], headings: NDArray[np.float64],
                size: float) -> list[NDArray[np.float64]]:
    """Notched arrowhead polygons centred on each point, pointing along its heading."""
    shape = np.array([[0.6, 0.0], [-0.4, 0.38], [-0.18, 0.0], [-0.4, -0.38]]) * size
    out = []
    for p, h in zip(tips, headings, strict=True):
        rot = np.array([[h[0], -h[1]], [h[1], h[0]]])
        out.append(shape @ rot.T + p)
    return out


def draw_scene(ax: Axes, geometry: Geometry) -> None:
    """Obstacles (grey discs, margin dashed) and the target (star, reach radius dotted)."""
    for cx, cy, r in geometry.obstacles:
        ax.add_patch(Circle((cx, cy), r, facecolor="0.55", edgecolor="0.25", lw=0.8, zorder=2))
        if geometry.margin > 0:
            ax.add_patch(Circle((cx, cy), r + geometry.margin, fill=False, ls="--", lw=0.7,
                                edgecolor="0.35", zorder=2))
    if geometry.target is not None:
        tx, ty = geometry.target
        ax.plot([tx], [ty], marker="*", ms=13, color="#e6a100", mec="k", mew=0.6, zorder=7,
                ls="none", label="target")
        if geometry.reach_radius > 0:
            ax.add_patch(Circle((tx, ty), geometry.reach_radius, fill=False, ls=":", lw=0.8,
                                edgecolor="#b07800", zorder=2))


def extent(trace: Trace) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Axis limits ``(lo (2,), hi (2,))`` holding the paths, obstacles (with margin) and target.

    Each side is at least 1.5·d_u long; 8% of the larger half-side is added as padding.
    """
    pos = np.asarray(trace.positions, dtype=np.float64).reshape(-1, 2)
    geo = trace.geometry
    parts = [pos[np.isfinite(pos).all(axis=1)],
             geo.obstacles[:, :2] - geo.obstacles[:, 2:] - geo.margin,
             geo.obstacles[:, :2] + geo.obstacles[:, 2:] + geo.margin]
    if geo.target is not None:
        parts += [geo.target[None] - geo.reach_radius, geo.target[None] + geo.reach_radius]
    box = np.concatenate([p for p in parts if len(p)] or [np.zeros((1, 2))])
    lo, hi = box.min(axis=0), box.max(axis=0)
    mid, half = 0.5 * (lo + hi), np.maximum(0.5 * (hi - lo), 0.75 * geo.d_u)
    half = half + 0.08 * float(half.max())
    return mid - half, mid + half


def draw_trajectories(ax: Axes, trace: Trace, color: str = COLORS[0]) -> None:
    """Paths, start dots, end arrowheads, final triangles and the scene of one run."""
    pos = np.asarray(trace.positions, dtype=np.float64)
    geo = trace.geometry
    draw_scene(ax, geo)
    segs = [pos[:, j][np.isfinite(pos[:, j]).all(axis=1)] for j in range(pos.shape[1])]
    ax.add_collection(LineCollection(segs, colors=color, linewidths=0.6, alpha=0.75, zorder=3))
    first = np.array([s[0] for s in segs if len(s)])
    final = pos[-1]
    present = np.isfinite(final).all(axis=1)
    last = final[present]
    i1, i2 = metrics.select_neighbours(last, geo.sr, params=geo.params, target=geo.target)
    tri = [(last[a], last[b]) for a, b in metrics.edge_pairs(i1, i2)]
    has = (i1 >= 0) & (i2 >= 0)
    tri += [(last[a], last[b]) for a, b in zip(i1[has], i2[has], strict=True)]
    if tri:
        ax.add_collection(LineCollection(tri, colors="0.45", linewidths=0.6, alpha=0.6,
                                         zorder=3.5))
    if len(first):
        ax.plot(first[:, 0], first[:, 1], "o", ms=3, mfc="white", mec=color, mew=0.7,
                zorder=4, ls="none")
    lo, hi = extent(trace)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    span = float(max(hi - lo))
    heads = _last_headings(pos)[present]
    size = min(0.02 * span, 0.5 * geo.d_u)
    ax.add_collection(PolyCollection(_arrowheads(last, heads, size), facecolors=color,
                                     edgecolors="k", linewidths=0.4, zorder=6))
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x (units)")
    ax.set_ylabel("y (units)")
    ax.grid(True, lw=0.3, alpha=0.5)
    title = trace.label if not trace.subtitle else f"{trace.label}\n{trace.subtitle}"
    ax.set_title(title, fontsize=9)


def draw_convergence(ax_err: Axes, ax_frac: Axes, traces: Sequence[Trace], tol: float) -> None:
    """Side-length error and fraction of edges within ``tol`` over time, one color per run."""
    for k, trace in enumerate(traces):
        c = trace.curves
        if c is None:
            continue
        color = COLORS[k % len(COLORS)]
        ax_err.plot(c.times, 100 * c.mean_side_error, color=color, lw=1.1,
                    label=f"{trace.label}: mean")
        ax_err.plot(c.times, 100 * c.neighbour_error, color=color, lw=0.7, ls=":",
                    label=f"{trace.label}: max neighbour")
        ax_frac.plot(c.times, 100 * c.edges_within, color=color, lw=1.1, label=trace.label)
    ax_err.axhline(100 * tol, color="k", lw=0.6, ls="--")
    ax_err.set_ylabel("|side − d_u| / d_u (%)")
    ax_err.set_yscale("symlog", linthresh=1.0)
    top = max([float(np.nanmax(100 * t.curves.neighbour_error, initial=0.0))
               for t in traces if t.curves is not None] or [100.0])
    ax_err.set_ylim(0, max(2.0 * top, 10.0))
    ax_err.grid(True, lw=0.3, alpha=0.5)
    ax_err.legend(fontsize=7, loc="upper right")
    ax_err.set_title("convergence of the triangles", fontsize=9)
    ax_frac.set_ylabel(f"edges within ±{100 * tol:g}% of d_u (%)")
    ax_frac.set_xlabel("time (s)")
    ax_frac.set_ylim(-3, 103)
    ax_frac.grid(True, lw=0.3, alpha=0.5)
    if len(traces) > 1:
        ax_frac.legend(fontsize=7, loc="lower right")


def _aspect(traces: Sequence[Trace]) -> float:
    ratios = []
    for t in traces:
        lo, hi = extent(t)
        ratios.append(float((hi[0] - lo[0]) / (hi[1] - lo[1])))
    return max(ratios)


def report_figure(traces: Sequence[Trace], tol: float = metrics.DEFAULT_TOL) -> Figure:
    """Trajectory panels (one per run) plus the two convergence panels (overlaid runs).

    Wide scenes (flocking) stack the runs in rows above the convergence panels; compact scenes
    sit side by side with the convergence panels in a column on the right.
    """
    k = len(traces)
    aspect = _aspect(traces)
    if aspect > 1.6:
        width = 11.0
        row_h = float(np.clip(width / aspect, 2.2, 6.0)) + 0.7
        fig = Figure(figsize=(width, k * row_h + 3.4), layout="constrained")
        grid = fig.add_gridspec(k + 1, 2, height_ratios=[row_h] * k + [3.4])
        for j, trace in enumerate(traces):
            draw_trajectories(fig.add_subplot(grid[j, :]), trace, COLORS[j % len(COLORS)])
        ax_err = fig.add_subplot(grid[k, 0])
        ax_frac = fig.add_subplot(grid[k, 1], sharex=ax_err)
        ax_err.set_xlabel("time (s)")
    else:
        fig = Figure(figsize=(5.6 * k + 5.0, 5.8), layout="constrained")
        grid = fig.add_gridspec(2, k + 1, width_ratios=[1.0] * k + [0.95])
        for j, trace in enumerate(traces):
            draw_trajectories(fig.add_subplot(grid[:, j]), trace, COLORS[j % len(COLORS)])
        ax_err = fig.add_subplot(grid[0, k])
        ax_frac = fig.add_subplot(grid[1, k], sharex=ax_err)
    draw_convergence(ax_err, ax_frac, traces, tol)
    return fig


def aggregation_figure(traces: Sequence[Trace], counts: Sequence[int], n: int) -> Figure:
    """Fig. 6: example runs side by side, plus the histogram of aggregation counts over seeds.

    Args:
        traces: Example runs (e.g. one with one aggregation, one with the most).
        counts: Final number of aggregations of every seed.
        n: Swarm size (the paper's bound ⌊n/3⌋ is marked).
    """
    k = len(traces)
    fig = Figure(figsize=(5.2 * k + 3.6, 5.4), layout="constrained")
    grid = fig.add_gridspec(1, k + 1, width_ratios=[1.0] * k + [0.62])
    for j, trace in enumerate(traces):
        draw_trajectories(fig.add_subplot(grid[0, j]), trace, COLORS[0])
    ax = fig.add_subplot(grid[0, k])
    values = np.asarray(counts, dtype=int)
    top = max(int(values.max(initial=1)), n // 3) + 1
    bins = np.arange(0, top + 1)
    hist = np.bincount(values, minlength=len(bins))[: len(bins)]
    ax.bar(bins, hist, width=0.7, color=COLORS[0], edgecolor="k", lw=0.5)
    ax.axvspan(0.5, n // 3 + 0.5, color="0.9", zorder=0,
               label=f"paper: 1..floor(n/3) = 1..{n // 3}")
    ax.set_xticks(bins)
    ax.set_xlabel("aggregations at the end")
    ax.set_ylabel("seeds")
    ax.set_title(f"{len(values)} seeds, n = {n}", fontsize=9)
    ax.legend(fontsize=7, loc="upper left")
    ax.grid(True, axis="y", lw=0.3, alpha=0.5)
    return fig


def side_lengths(positions: ArrayLike) -> NDArray[np.float64]:
    """The three side lengths of a three-robot run, shape ``(T, 3)``: |01|, |12|, |20|."""
    pos = np.asarray(positions, dtype=np.float64)
    return np.stack([np.hypot(*(pos[:, a] - pos[:, b]).T) for a, b in ((0, 1), (1, 2), (2, 0))],
                    axis=1)


def fig3_figure(rows: Sequence[tuple[str, Sequence[tuple[str, NDArray[np.float64],
                                                         NDArray[np.float64]]]]],
                d_u: float, band: float, zoom: float = 10.0) -> Figure:
    """The paper's Fig. 3: side lengths over time, one panel per start, one row per speed model.

    Args:
        rows: ``(speed model, [(start label, times (T,), positions (T, 3, 2)), ...])`` per row.
        d_u: Desired side length, units (drawn as a line with the ±``band`` relative band).
        band: Relative half width of the band, e.g. 0.02.
        zoom: Seconds at the end shown magnified in an inset (the residual oscillation).
    """
    ncol = max(len(r[1]) for r in rows)
    fig = Figure(figsize=(3.3 * ncol, 2.9 * len(rows)), layout="constrained")
    axes = fig.subplots(len(rows), ncol, squeeze=False, sharey="row")
    for r, (model, panels) in enumerate(rows):
        for c, (label, times, pos) in enumerate(panels):
            ax = axes[r][c]
            sides = side_lengths(pos)
            for s in range(3):
                ax.plot(times, sides[:, s], lw=1.0, color=COLORS[s],
                        label=("|r0 r1|", "|r1 r2|", "|r2 r0|")[s])
            ax.axhspan(d_u * (1 - band), d_u * (1 + band), color="0.85", zorder=0)
            ax.axhline(d_u, color="k", lw=0.6, ls="--")
            ax.set_title(f"{label} — {model}", fontsize=9)
            ax.set_xlabel("time (s)")
            ax.grid(True, lw=0.3, alpha=0.5)
            top = float(np.nanmax(sides))
            ax.set_ylim(0, max(top * 1.05, 2.2 * d_u))
            end = times >= times[-1] - zoom
            if end.sum() > 1:  # inset: the final oscillation, invisible at full scale
                dev = float(np.nanmax(np.abs(sides[end] - d_u)))
                half = max(1.6 * dev, 1e-3 * d_u)
                ins = ax.inset_axes((0.40, 0.38, 0.56, 0.38))
                for s in range(3):
                    ins.plot(times[end], sides[end, s], lw=0.8, color=COLORS[s])
                ins.axhline(d_u, color="k", lw=0.5, ls="--")
                ins.set_ylim(d_u - half, d_u + half)
                ins.tick_params(labelsize=6)
                ins.ticklabel_format(axis="y", useOffset=False)
                ins.set_title(f"last {zoom:g} s: ±{dev / d_u:.2%} of d_u", fontsize=7, pad=2)
            if c == 0:
                ax.set_ylabel("side length (units)")
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside upper center", ncols=3, fontsize=8)
    return fig


def save(fig: Figure, path: str | Path, dpi: int = 150) -> Path:
    """Writes ``fig`` as PNG, as its partial file renamed into place once written
    (``deploy.recording.output``): an existing ``path`` is replaced atomically.

    Raises:
        ConfigError: when the file cannot be written (missing folder, no permission).
    """
    out = Path(path)
    try:
        with atomic_output(out) as part:
            fig.savefig(part, dpi=dpi, format="png")
    except (OSError, RecordingError) as exc:
        detail = exc.strerror if isinstance(exc, OSError) and exc.strerror else exc
        raise ConfigError(f"cannot write {out}: {detail}") from None
    return out

