"""What a sweep writes from its finished runs: the runs table, the summary and the plots.

Rules:
1. ``runs.csv`` (or ``runs.parquet``): one row per run, sorted by grid point then seed; the
   columns are the union of the rows' keys, in first-seen order. Empty cells are None.
2. ``summary.csv`` and ``summary.md``: per grid point and metric, the number of runs with a
   value, the mean and its 95% confidence interval: Student's t for a number, Wilson's score
   interval for a yes/no metric (a fraction). ``time_to_converge_s`` also gets
   ``converged``: the fraction of runs that converged at all (its mean is over those).
3. ``plots/<metric>--<key>.png``: the mean and its interval against each grid key's values,
   the other keys pooled. Matplotlib's Agg backend; nothing is shown.
4. Every file is written atomically (``world.files.write_atomic``); all of them are rebuilt from
   ``runs/`` each time, so a resumed sweep ends with the same tables as one that never stopped.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from deploy.sweep.plan import Plan, run_id
from protocol.errors import ConfigError
from world.files import write_atomic

#: Columns that are not metrics (identity and scenario values).
NOT_METRICS = ("run_id", "seed", "scenario", "mode", "wall_s", "tol", "window_s", "d_u", "sr",
               "curve_stride", "frames", "duration_s", "robots")


def ordered(plan: Plan, rows: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """The plan's finished rows in plan order (rule 1)."""
    out = []
    for p in plan.points:
        toml = p.scenario.to_toml()
        for s in plan.seeds:
            rid = run_id(toml, s, plan.duration, plan.stride)
            if rid in rows:
                out.append(rows[rid])
    return out


def columns(rows: Sequence[dict[str, Any]]) -> list[str]:
    seen: dict[str, None] = {}
    for r in rows:
        seen.update(dict.fromkeys(r))
    return list(seen)


def write_runs(rows: Sequence[dict[str, Any]], out: Path, fmt: str) -> Path:
    """Writes the runs table (rule 1) and returns its path."""
    cols = columns(rows)
    if fmt == "parquet":
        import pyarrow as pa
        import pyarrow.parquet as pq

        table = pa.Table.from_pylist([{c: r.get(c) for c in cols} for r in rows])
        buf = pa.BufferOutputStream()
        pq.write_table(table, buf)
        path = out / "runs.parquet"
        write_atomic(path, buf.getvalue().to_pybytes())
        return path
    text = io.StringIO()
    w = csv.DictWriter(text, fieldnames=cols, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({c: "" if r.get(c) is None else r.get(c) for c in cols})
    path = out / "runs.csv"
    write_atomic(path, text.getvalue())
    return path


def check_format(fmt: str) -> None:
    """Raises ``ConfigError`` for an unknown format, or Parquet without pyarrow."""
    if fmt not in ("csv", "parquet"):
        raise ConfigError(f"--format must be csv or parquet, got {fmt!r}")
    if fmt == "parquet":
        try:
            import pyarrow.parquet  # noqa: F401
        except ImportError:
            raise ConfigError("--format parquet needs pyarrow (pip install pyarrow)") from None


def metric_names(rows: Sequence[dict[str, Any]]) -> list[str]:
    """The metric columns: numbers or yes/no values that are not scenario values."""
    names = []
    for c in columns(rows):
        if "." in c or c in NOT_METRICS or c == "obstacles":
            continue
        vals = [r.get(c) for r in rows if r.get(c) is not None]
        if c == "time_to_converge_s" or (vals and all(isinstance(v, bool | int | float)
                                                      for v in vals)):
            names.append(c)
    return names


def interval(values: Sequence[Any]) -> dict[str, Any]:
    """``n, mean, lo, hi`` of a metric's values (rule 2); None entries are left out."""
    vals = [v for v in values if v is not None]
    if not vals:
        return {"n": 0, "mean": None, "lo": None, "hi": None}
    k = len(vals)
    if all(isinstance(v, bool) for v in vals):
        p, z = sum(vals) / k, 1.959963984540054
        centre = (p + z * z / (2 * k)) / (1 + z * z / k)
        half = z * math.sqrt(p * (1 - p) / k + z * z / (4 * k * k)) / (1 + z * z / k)
        return {"n": k, "mean": p, "lo": centre - half, "hi": centre + half}
    x = np.asarray(vals, dtype=np.float64)
    mean = float(x.mean())
    if k < 2:
        return {"n": k, "mean": mean, "lo": None, "hi": None}
    half = float(stats.t.ppf(0.975, k - 1) * x.std(ddof=1) / math.sqrt(k))
    return {"n": k, "mean": mean, "lo": mean - half, "hi": mean + half}


def summary_rows(plan: Plan, rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per grid point and metric (rule 2)."""
    keys = [k for k, _ in plan.grid]
    out = []
    for p in plan.points:
        values = dict(p.values)
        mine = [r for r in rows
                if all(json.dumps(r.get(k)) == json.dumps(_typed(p, k)) for k in keys)]
        for m in metric_names(rows):
            got = [r.get(m) for r in mine]
            out.append({**{k: values[k] for k in keys}, "metric": m, **interval(got)})
            if m == "time_to_converge_s":
                conv = [g is not None for g in got]
                out.append({**{k: values[k] for k in keys}, "metric": "converged",
                            **interval(conv)})
    return out


def _typed(point: Any, key: str) -> Any:
    section, _, name = key.partition(".")
    value = point.scenario.raw.get(section, {}).get(name)
    return json.dumps(value) if isinstance(value, list) else value


def _fmt(x: Any) -> str:
    return "" if x is None else f"{x:.4g}"


def write_summary(plan: Plan, rows: Sequence[dict[str, Any]], out: Path) -> list[dict[str, Any]]:
    """Writes ``summary.csv`` and ``summary.md`` (rule 2); returns the summary rows."""
    summ = summary_rows(plan, rows)
    keys = [k for k, _ in plan.grid]
    cols = [*keys, "metric", "n", "mean", "lo", "hi"]
    text = io.StringIO()
    w = csv.DictWriter(text, fieldnames=cols, lineterminator="\n")
    w.writeheader()
    for r in summ:
        w.writerow({c: "" if r.get(c) is None else r[c] for c in cols})
    write_atomic(out / "summary.csv", text.getvalue())
    lines = [f"# tfa sweep {plan.spec}: {plan.runs} runs, {len(plan.seeds)} seeds per point",
             "", "Mean and 95% interval (Student's t; Wilson for fractions).", "",
             "| " + " | ".join([*keys, "metric", "n", "mean", "95% CI"]) + " |",
             "|" + "---|" * (len(keys) + 4)]
    for r in summ:
        ci = "" if r["lo"] is None else f"[{_fmt(r['lo'])}, {_fmt(r['hi'])}]"
        lines.append("| " + " | ".join([*(str(r[k]) for k in keys), r["metric"], str(r["n"]),
                                        _fmt(r["mean"]), ci]) + " |")
    write_atomic(out / "summary.md", "\n".join(lines) + "\n")
    return summ


def _number(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


def write_plots(plan: Plan, rows: Sequence[dict[str, Any]], out: Path) -> list[Path]:
    """One PNG per metric and grid key (rule 3); returns the paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    (out / "plots").mkdir(exist_ok=True)
    paths = []
    metrics = metric_names(rows)
    if "time_to_converge_s" in metrics:
        rows = [{**r, "converged": r.get("time_to_converge_s") is not None} for r in rows]
        metrics.append("converged")
    for key, values in plan.grid:
        xs = [_number(v) for v in values]
        numeric = all(x is not None for x in xs)
        pos = [float(x) for x in xs] if numeric else list(range(len(values)))  # type: ignore[arg-type]
        for m in metrics:
            stats_ = []
            for v in values:
                point = next(p for p in plan.points if dict(p.values)[key] == v)
                want = json.dumps(_typed(point, key))
                stats_.append(interval([r.get(m) for r in rows
                                        if json.dumps(r.get(key)) == want]))
            fig, ax = plt.subplots(figsize=(5, 3.5))
            ok = [i for i, s in enumerate(stats_) if s["mean"] is not None]
            y = np.array([stats_[i]["mean"] for i in ok], dtype=float)
            lo = np.array([stats_[i]["lo"] if stats_[i]["lo"] is not None else stats_[i]["mean"]
                           for i in ok], dtype=float)
            hi = np.array([stats_[i]["hi"] if stats_[i]["hi"] is not None else stats_[i]["mean"]
                           for i in ok], dtype=float)
            err = [np.maximum(y - lo, 0), np.maximum(hi - y, 0)]
            ax.errorbar([pos[i] for i in ok], y, yerr=err, marker="o", capsize=3)
            if not numeric:
                ax.set_xticks(pos, values)
            ax.set_xlabel(key)
            ax.set_ylabel(m)
            ax.set_title(f"{plan.spec}: {m} (mean, 95% CI)", fontsize=9)
            ax.grid(alpha=0.3)
            fig.tight_layout()
            path = out / "plots" / f"{m}--{key}.png"
            png = io.BytesIO()
            fig.savefig(png, format="png", dpi=90)
            plt.close(fig)
            write_atomic(path, png.getvalue())
            paths.append(path)
    return paths
