"""The work of one sweep task, as a worker runs it: scenario text and seeds in, rows out.

Rules:
1. Pure but for the clock of ``wall_s``: the scenario is parsed from its text (so a remote
   worker needs no file), the seeds run as one ``world.ensemble.simulate_many`` ensemble (bit
   for bit the independent ``simulate`` runs), and each run is measured by
   ``deploy.analysis.report.summarise``: every metric of ``tfa report``.
2. A row is flat and JSON-ready: ``run_id``, ``seed``, the scenario's values as
   ``section.key`` columns (lists and the obstacles as JSON text), then the metrics, then
   two outcomes of a sweep's own (``extra_outcomes``): whether the robots come to rest, and the
   aggregation count under the plain distance rule the metrics reject (links <= 2·d_u), for
   comparing definitions.
"""

from __future__ import annotations

import json
import math
import time
from typing import Any

import numpy as np

from deploy.analysis.report import summarise
from deploy.sweep.plan import Task
from world.ensemble import simulate_many
from world.metrics import DEFAULT_WINDOW, count_aggregations
from world.scenario import Scenario, parse


def scenario_columns(scen: Scenario) -> dict[str, Any]:
    """The scenario's values as ``section.key`` columns (rule 2)."""
    out: dict[str, Any] = {}
    for name, table in scen.raw.items():
        if name == "obstacles":
            out["obstacles"] = json.dumps(table)
            continue
        for key, value in table.items():
            out[f"{name}.{key}"] = json.dumps(value) if isinstance(value, list) else value
    return out


def _clean(value: Any) -> Any:
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


#: A robot is at rest when its mean speed over the last ``window_s`` is below this fraction of
#: ``control.v_max``.
REST_FRACTION = 0.01


def extra_outcomes(times: np.ndarray, positions: np.ndarray, scen: Scenario,
                   window: float = DEFAULT_WINDOW) -> dict[str, Any]:
    """``final_mean_speed`` (units/s: the largest over robots of path length / ``window`` over
    the last ``window`` seconds), ``at_rest`` (that speed < ``REST_FRACTION``·v_max) and
    ``resting_fraction`` (the fraction of robots below it) and ``aggregations_2du``
    (components of links <= 2·d_u at the last frame).

    Args:
        times: Shape ``(T,)``, s.
        positions: Shape ``(T, n, 2)``, units.
        scen: The scenario (d_u, v_max).
        window: Seconds at the end of the run.
    """
    k0 = int(np.searchsorted(times, times[-1] - window))
    span = float(times[-1] - times[k0])
    steps = np.diff(positions[k0:], axis=0)
    path = np.hypot(steps[..., 0], steps[..., 1]).sum(axis=0)        # (n,)
    speed = float(path.max() / span) if span > 0 else float("nan")
    rest = REST_FRACTION * scen.control.v_max
    return {"final_mean_speed": speed, "at_rest": bool(speed < rest),
            "resting_fraction": float(np.mean(path / span < rest)) if span > 0 else None,
            "aggregations_2du": count_aggregations(positions[-1], 2.0 * scen.swarm.d_u)}


def run_task(task: Task) -> list[dict[str, Any]]:
    """Runs every seed of ``task`` and returns one row per run, in seed order."""
    scen = parse(task.toml, task.source)
    started = time.perf_counter()
    ens = simulate_many(scen, list(task.seeds), duration=task.duration)
    wall = (time.perf_counter() - started) / len(task.seeds)
    columns = scenario_columns(scen)
    rows = []
    for k, (seed, rid) in enumerate(zip(task.seeds, task.ids, strict=True)):
        summary, _ = summarise(ens.times, ens.positions[k], scen, stride=task.stride)
        rows.append({"run_id": rid, "seed": int(seed), **columns,
                     **{m: _clean(v) for m, v in summary.items()},
                     **{m: _clean(v) for m, v in
                        extra_outcomes(ens.times, ens.positions[k], scen).items()},
                     "wall_s": wall})
    return rows
