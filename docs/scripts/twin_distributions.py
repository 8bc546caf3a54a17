"""Outcome distributions of ``tfa spawn`` runs against 100-seed sweeps of the twin and the
synchronous batch simulator (the README's comparison).

Usage: python docs/scripts/twin_distributions.py SPAWN_DIR SWEEPS_DIR

SPAWN_DIR: ``<fig>-s<seed>.mcap`` from ``tfa spawn``. SWEEPS_DIR: ``twin-<fig>`` and
``sync-<fig>`` folders of ``tfa sweep`` (docs/scripts/science.sh, 100 seeds, stride 5). Spawn
runs are measured from their first motion with the same stride. Tests: Mann–Whitney U for the
continuous outcomes, Fisher's exact test (one aggregation or more) for the counts.
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import numpy as np
from scipy import stats

from deploy.analysis.report import load_recording, summarise


def spawn_rows(spawn: Path, fig: str) -> list[dict[str, object]]:
    out = []
    for f in sorted(spawn.glob(f"{fig}-s*.mcap")):
        rec = load_recording(f)
        pos = rec.positions
        moved = np.flatnonzero(np.nanmax(np.abs(pos - pos[0]), axis=(1, 2)) > 0)
        k0 = max(int(moved[0]) - 1, 0) if len(moved) else 0
        summ, _ = summarise(rec.times[k0:] - rec.times[k0], pos[k0:], rec.scenario, stride=5)
        out.append(summ)
    return out


def sweep_rows(path: Path) -> list[dict[str, object]]:
    with (path / "runs.csv").open() as f:
        rows = [r for r in csv.DictReader(f) if r["control.speed_model"] == "constant"]
    return [{k: (None if v == "" else float(v) if k != "control.speed_model" else v)
             for k, v in r.items() if k in ("final_aggregations", "time_to_converge_s",
                                            "final_mean_side_error", "final_neighbour_error")}
            for r in rows]


def describe(rows: list[dict[str, object]]) -> dict[str, object]:
    agg = np.array([float(r["final_aggregations"]) for r in rows])
    conv = np.array([float(r["time_to_converge_s"]) for r in rows
                     if r["time_to_converge_s"] is not None])
    err = np.array([float(r["final_mean_side_error"]) for r in rows])
    return {"n": len(rows), "agg": agg, "conv": conv, "err": err}


def q(x: np.ndarray) -> str:
    """``median [25th, 75th percentile]``, or a dash for no values."""
    if not len(x):
        return "—"
    return f"{np.median(x):.3g} [{np.percentile(x, 25):.3g}, {np.percentile(x, 75):.3g}]"


def main() -> None:
    spawn, sweeps = Path(sys.argv[1]), Path(sys.argv[2])
    print("| scenario | runner | runs | aggregations 1/2/3 | converged | converged at, s: "
          "median [IQR] | final mean side error: median [IQR] | p vs spawn (aggregations; "
          "converged at; side error) |")
    print("|---|---|---|---|---|---|---|---|")
    for fig in ("fig5", "fig6"):
        ref = describe(spawn_rows(spawn, fig))
        for label, rows in (("tfa spawn", None), ("twin", sweeps / f"twin-{fig}"),
                            ("sync batch", sweeps / f"sync-{fig}")):
            d = ref if rows is None else describe(sweep_rows(rows))
            agg = d["agg"]
            hist = "/".join(str(int((agg == k).sum())) for k in (1, 2, 3))
            conv, err = d["conv"], d["err"]
            if rows is None:
                p = "—"
            else:
                ra = ref["agg"]
                fa = stats.fisher_exact([[int((ra == 1).sum()), int((ra > 1).sum())],
                                         [int((agg == 1).sum()), int((agg > 1).sum())]]).pvalue
                both = len(conv) and len(ref["conv"])
                pc = stats.mannwhitneyu(ref["conv"], conv).pvalue if both else float("nan")
                pe = stats.mannwhitneyu(ref["err"], err).pvalue
                p = f"{fa:.2f}; {pc:.2f}; {pe:.2f}"
            print(f"| {fig} | {label} | {d['n']} | {hist} | {len(conv)}/{d['n']} | {q(conv)} | "
                  f"{q(err)} | {p} |")


if __name__ == "__main__":
    main()
