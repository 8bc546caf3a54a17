"""The work of one sweep task, as a worker runs it: scenario text and seeds in, rows out.

Rules:
1. Pure but for the clock of ``wall_s``: the scenario is parsed from its text (so a remote
   worker needs no file), the seeds run as one ``world.ensemble.simulate_many`` ensemble (bit
   for bit the independent ``simulate`` runs), and each run is measured by
   ``deploy.analysis.report.summarise``: every metric of ``tfa report``.
2. A row is flat and JSON-ready: ``run_id``, ``seed``, the scenario's values as
   ``section.key`` columns (lists and the obstacles as JSON text), then the metrics.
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
                     **{m: _clean(v) for m, v in summary.items()}, "wall_s": wall})
    return rows
