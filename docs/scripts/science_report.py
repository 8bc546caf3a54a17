"""Tables and plots of docs/science.md from the sweeps of docs/scripts/science.sh.

Usage: python docs/scripts/science_report.py SWEEPS_DIR IMG_DIR > tables.md
"""

from __future__ import annotations

import csv
import math
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

Z = 1.959963984540054


def rows(path: Path) -> list[dict[str, str]]:
    with (path / "runs.csv").open() as f:
        return list(csv.DictReader(f))


def wilson(k: int, n: int) -> str:
    if n == 0:
        return "—"
    p = k / n
    c = (p + Z * Z / (2 * n)) / (1 + Z * Z / n)
    h = Z * math.sqrt(p * (1 - p) / n + Z * Z / (4 * n * n)) / (1 + Z * Z / n)
    return f"{100 * p:.0f}% [{100 * max(c - h, 0):.0f}, {100 * min(c + h, 1):.0f}]"


def group(rs: list[dict[str, str]], keys: list[str]) -> dict[tuple[str, ...], list[dict[str, str]]]:
    out: dict[tuple[str, ...], list[dict[str, str]]] = {}
    for r in rs:
        out.setdefault(tuple(r[k] for k in keys), []).append(r)
    return out


def floats(rs: list[dict[str, str]], key: str) -> np.ndarray:
    return np.array([float(r[key]) for r in rs if r[key] != ""], dtype=float)


def line(label: tuple[str, ...], rs: list[dict[str, str]]) -> str:
    n = int(rs[0]["scenario.n"])
    agg = floats(rs, "final_aggregations").astype(int)
    agg2 = floats(rs, "aggregations_2du").astype(int)
    conv = floats(rs, "time_to_converge_s")
    rest = sum(r["at_rest"] == "True" for r in rs)
    err = floats(rs, "final_mean_side_error")
    q = (f"{np.median(conv):.1f} [{np.percentile(conv, 25):.1f}, {np.percentile(conv, 75):.1f}]"
         if len(conv) else "—")
    hist = "/".join(str(int((agg == k).sum())) for k in (1, 2, 3)) + f"/{int((agg >= 4).sum())}"
    return (f"| {' | '.join(v.strip(chr(39)) for v in label)} | {len(rs)} | {hist} | "
            f"{agg.max()} (⌊n/3⌋ = {n // 3}) | {np.mean(agg2):.2f} | "
            f"{wilson(len(conv), len(rs))} | {q} | {wilson(rest, len(rs))} | "
            f"{np.median(err):.3g} |")


HEADER = ("| aggregations 1/2/3/4+ | most | mean with 2·d_u links | converged | "
          "converged at, s: median [IQR] | at rest | median final side error |")


def table(title: str, rs: list[dict[str, str]], keys: list[str]) -> None:
    print(f"\n#### {title}\n")
    print("| " + " | ".join(k.split(".")[-1] for k in keys) + " | runs " + HEADER)
    print("|" + "---|" * (len(keys) + 8))
    for label, g in sorted(group(rs, keys).items(), key=lambda kv: [_key(v) for v in kv[0]]):
        print(line(label, g))


def _key(v: str) -> tuple[float, str]:
    try:
        return (float(v.strip("[]").split(",")[0]), "")
    except ValueError:
        return (math.inf, v)


def shared(sweeps: Path, n: int, speed: str | None = None) -> list[dict[str, str]]:
    """The rows of sweep ``n`` (fig6 settings) with ``n`` robots: the setting other sweeps
    share (d_u = 3, box 15, no noise); ``speed`` keeps one speed model."""
    if not (sweeps / "n" / "runs.csv").exists():
        return []
    return [{"sensor.noise_std": "0.0", **r} for r in rows(sweeps / "n")
            if int(r["scenario.n"]) == n
            and (speed is None or r["control.speed_model"].strip("'") == speed)]


def curves(ax_conv: plt.Axes, ax_agg: plt.Axes, ax_rest: plt.Axes, rs: list[dict[str, str]],
           key: str, label: str, x_of=float) -> None:
    for speed, g in sorted(group(rs, ["control.speed_model"]).items()):
        pts = sorted(group(g, [key]).items(), key=lambda kv: x_of(kv[0][0]))
        x = [x_of(k[0]) for k, _ in pts]
        conv = [np.mean([r["time_to_converge_s"] != "" for r in v]) for _, v in pts]
        agg = [np.mean(floats(v, "final_aggregations")) for _, v in pts]
        rest = [np.mean([r["at_rest"] == "True" for r in v]) for _, v in pts]
        name = speed[0].strip("'")
        ax_conv.plot(x, conv, "o-", label=name)
        ax_agg.plot(x, agg, "o-", label=name)
        ax_rest.plot(x, rest, "o-", label=name)
    for ax, yl in ((ax_conv, "converged (fraction)"), (ax_agg, "aggregations (mean)"),
                   (ax_rest, "at rest (fraction)")):
        ax.set_xlabel(label)
        ax.set_ylabel(yl)
        ax.grid(alpha=0.3)
    ax_conv.legend(fontsize=8)


def figure(rs: list[dict[str, str]], key: str, label: str, out: Path, x_of=float,
           logx: bool = False) -> None:
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.4))
    curves(*axes, rs, key, label, x_of)
    if logx:
        for ax in axes:
            ax.set_xscale("log")
    fig.tight_layout()
    fig.savefig(out, dpi=90)
    plt.close(fig)


def cdf(groups: dict[str, list[dict[str, str]]], out: Path, title: str) -> None:
    fig, ax = plt.subplots(figsize=(6, 3.6))
    for name, rs in groups.items():
        t = np.sort(floats(rs, "time_to_converge_s"))
        if len(t):
            ax.step(np.r_[0, t], np.arange(len(t) + 1) / len(rs), where="post", label=name)
    ax.set_xlabel("time to converge, s (5% of d_u, held 5 s to the end)")
    ax.set_ylabel("fraction of runs converged")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out, dpi=90)
    plt.close(fig)


def main() -> None:
    sweeps, img = Path(sys.argv[1]), Path(sys.argv[2])
    img.mkdir(parents=True, exist_ok=True)
    speed = ["control.speed_model"]
    have = {p.name for p in sweeps.iterdir() if (p / "runs.csv").exists()}
    for twin in ("twin-fig5", "twin-fig6"):
        if twin in have:
            table(f"{twin}: the process twin", rows(sweeps / twin), speed)
    if "n" in have:
        rs = rows(sweeps / "n")
        table("swarm size n (fig6 settings)", rs, ["scenario.n", *speed])
        figure(rs, "scenario.n", "n (robots), start box 15 × 15", img / "science-n.png",
               logx=True)
        cdf({f"n={k[0]} {k[1].strip(chr(39))}": v
             for k, v in sorted(group(rs, ["scenario.n", *speed]).items(),
                                key=lambda kv: (_key(kv[0][0]), kv[0][1]))},
            img / "science-convergence-n.png", "fig6 settings, 100 seeds each")
    if "n-long" in have:
        table("n = 50 and 100 for 120 s", rows(sweeps / "n-long"), ["scenario.n", *speed])
    if "du" in have:
        rs = rows(sweeps / "du") + shared(sweeps, 10)
        table("d_u / SR (n = 10, SR = 20)", rs, ["swarm.d_u", *speed])
        figure(rs, "swarm.d_u", "d_u / SR", img / "science-du.png", x_of=lambda v: float(v) / 20)
    if "density" in have:
        rs = rows(sweeps / "density") + shared(sweeps, 20, "constant")
        table("density (n = 20)", rs, ["swarm.box_size", *speed])
        figure(rs, "swarm.box_size", "robots per unit² of the start box",
               img / "science-density.png",
               x_of=lambda v: 20 / float(v.strip("[]").split(",")[0]) ** 2, logx=True)
    if "noise" in have:
        rs = rows(sweeps / "noise") + shared(sweeps, 10)
        table("sensor noise (n = 10, d_u = 3)", rs, ["sensor.noise_std", *speed])
        figure(rs, "sensor.noise_std", "noise σ / d_u", img / "science-noise.png",
               x_of=lambda v: float(v) / 3)


if __name__ == "__main__":
    main()
