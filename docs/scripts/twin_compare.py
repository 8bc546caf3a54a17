"""Compares ``tfa spawn`` recordings with the batch twin of the same scenario and seed.

Usage: python docs/scripts/twin_compare.py SPAWN_DIR [--delay 0.002]

SPAWN_DIR holds ``<scenario>-s<seed>.mcap`` from ``tfa spawn <scenario> --seed <seed> --record``.
Each recording is measured from its first motion (the world runs before the agents start), with
``deploy.analysis.report.summarise``; the twin (``batch.timing = "processes"``) and the
synchronous batch run the same scenario and seed for the same span. Prints a markdown table per
scenario and the medians of each outcome.
"""

from __future__ import annotations

import argparse
import re
import statistics
from pathlib import Path

import numpy as np

from deploy.analysis.report import load_recording, summarise
from world.batch import simulate
from world.scenario import load

OUTCOMES = ("final_aggregations", "time_to_converge_s", "final_mean_side_error",
            "final_neighbour_error")


def spawn_outcomes(path: Path) -> tuple[dict[str, object], float]:
    rec = load_recording(path)
    pos = rec.positions
    moved = np.flatnonzero(np.nanmax(np.abs(pos - pos[0]), axis=(1, 2)) > 0)
    k0 = max(int(moved[0]) - 1, 0) if len(moved) else 0
    times = rec.times[k0:] - rec.times[k0]
    summary, _ = summarise(times, pos[k0:], rec.scenario)
    return summary, float(times[-1])


def fmt(v: object) -> str:
    if v is None:
        return "—"
    if isinstance(v, float):
        return f"{v:.3g}"
    return str(v)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("spawn_dir", type=Path)
    ap.add_argument("--delay", type=float, default=0.002)
    args = ap.parse_args()
    runs: dict[str, list[tuple[int, Path]]] = {}
    for f in sorted(args.spawn_dir.glob("*-s*.mcap")):
        m = re.fullmatch(r"(.+)-s(\d+)\.mcap", f.name)
        if m:
            runs.setdefault(m[1], []).append((int(m[2]), f))
    for name, files in runs.items():
        rows = {"spawn": [], "twin": [], "sync": []}
        print(f"\n### {name}\n")
        print("| seed | runner | aggregations | converged at (s) | mean side error | "
              "max neighbour error |")
        print("|---|---|---|---|---|---|")
        for seed, f in sorted(files):
            spawn, span = spawn_outcomes(f)
            dur = round(span, 1)
            twin_s = load(name, ["batch.timing='processes'", f"batch.delay={args.delay!r}",
                                 f"scenario.duration={dur!r}"])
            sync_s = load(name, [f"scenario.duration={dur!r}"])
            out = {"spawn": spawn}
            for label, scen in (("twin", twin_s), ("sync", sync_s)):
                run = simulate(scen, seed)
                out[label], _ = summarise(run.times, run.positions, scen)
            for label, summ in out.items():
                rows[label].append(summ)
                print(f"| {seed} | {label} | " + " | ".join(fmt(summ[k]) for k in OUTCOMES)
                      + " |")
        print("\n| runner | aggregations (1/2/3+) | converged | median converged at (s) | "
              "median mean side error | median max neighbour error |")
        print("|---|---|---|---|---|---|")
        for label, summs in rows.items():
            agg = [s["final_aggregations"] for s in summs]
            conv = [s["time_to_converge_s"] for s in summs if s["time_to_converge_s"] is not None]
            counts = "/".join(str(sum(1 for a in agg if a == k)) for k in (1, 2)) + \
                f"/{sum(1 for a in agg if a >= 3)}"
            med = fmt(statistics.median(conv)) if conv else "—"
            print(f"| {label} | {counts} | {len(conv)}/{len(summs)} | {med} | "
                  f"{fmt(statistics.median(s['final_mean_side_error'] for s in summs))} | "
                  f"{fmt(statistics.median(s['final_neighbour_error'] for s in summs))} |")


if __name__ == "__main__":
    main()
