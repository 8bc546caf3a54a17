"""The figure of ``tfa compare``: each law's metrics over time, overlaid.

Rules:
1. A thin shell over matplotlib's object API (Agg), like ``deploy.view.plots``: no pyplot,
   no I/O but ``deploy.view.plots.save``.
2. Per law and metric it draws the median over seeds at each instant, with the min–max band.
"""

from __future__ import annotations

import warnings
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.figure import Figure

if TYPE_CHECKING:
    from deploy.analysis.compare import LawResult

#: (curve, axis label), one panel each.
PANELS = (("target_distance", "centroid → target (units)"),
          ("min_pair", "min pair distance (d_u)"),
          ("order", "order (SwarmLab)"),
          ("deviation_energy", "deviation energy (/d_u²)"),
          ("lattice_fraction", "pairs < 1.2·d_u within ±10%"),
          ("lattice_error", "lattice error"))


def compare_figure(results: list[LawResult], title: str) -> Figure:
    """Every law's curves (``RunMetrics.curves``), one panel per metric of ``PANELS``."""
    panels = [p for p in PANELS
              if any(np.isfinite(r.curves[p[0]]).any() for res in results for r in res.runs)]
    cols = 3
    rows = -(-len(panels) // cols)
    fig = Figure(figsize=(5.0 * cols, 3.6 * rows), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    for ax in axes[len(panels):]:
        ax.set_visible(False)
    axes = axes[:len(panels)]
    for ax, (name, label) in zip(axes, panels, strict=True):
        for res in results:
            width = min(len(r.times) for r in res.runs)
            times = res.runs[0].times[:width]
            stack = np.stack([r.curves[name][:width] for r in res.runs])
            with warnings.catch_warnings():  # all-NaN instants (order at rest) stay NaN
                warnings.simplefilter("ignore", RuntimeWarning)
                mid = np.nanmedian(stack, axis=0) if np.isfinite(stack).any() else stack[0]
                low, high = np.nanmin(stack, axis=0), np.nanmax(stack, axis=0)
            (line,) = ax.plot(times, mid, label=res.law)
            ax.fill_between(times, low, high, color=line.get_color(), alpha=0.15, linewidth=0)
        ax.set_xlabel("time (s)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend()
    fig.suptitle(title)
    return fig
