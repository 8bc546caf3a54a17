"""``tfa compare SCENARIO --laws tfa olfati_saber reynolds --seeds K``: laws side by side.

Rules:
1. A thin shell over ``deploy.analysis.compare`` (each law's own batch runs on the same seeds,
   one set of metrics): it prints one row per law (median and min–max over seeds), or JSON;
   ``--png`` draws ``deploy.view.compare_figure``.
2. An unknown law, a bad scenario or a bad option is one line and exit 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from deploy.cli_args import add_overrides_argument
from protocol.errors import ConfigError

HELP = "run several control laws on the same scenario and seeds and compare their metrics"
EXAMPLE = ("  tfa compare flock20 --laws tfa olfati_saber reynolds --seeds 5\n"
           "  tfa compare fig9b --seeds 20 --json\n"
           "  tfa compare fig6 --laws tfa olfati_saber --seeds 10 --png fig6-laws.png")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from agents.laws import LAW_NAMES

    parser.add_argument("scenario", help="scenario name (e.g. fig9b) or path to a .toml file")
    parser.add_argument("--laws", nargs="+", default=list(LAW_NAMES), metavar="LAW",
                        help=f"laws to run (default: all; known: {', '.join(LAW_NAMES)})")
    parser.add_argument("--seeds", type=int, default=5, metavar="K",
                        help="run seeds FIRST .. FIRST+K-1 for every law (default 5)")
    parser.add_argument("--first-seed", type=int, default=0, metavar="FIRST",
                        help="the first seed (default 0)")
    parser.add_argument("--duration", type=float, default=None,
                        help="simulated seconds (default: the scenario's)")
    add_overrides_argument(parser)
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")
    parser.add_argument("--png", metavar="OUT.png", help="draw the metrics over time, overlaid")


def _cell(result: Any, key: str, fmt: str) -> str:
    runs = len(result.runs)
    if key == "reached":
        values = [r.reached for r in result.runs]
        return "—" if None in values else f"{sum(values)}/{runs}"
    spread = result.spread(key)
    if spread.count == 0:
        never = key == "time_to_target" and result.runs[0].reached is not None
        return "never" if never else "—"
    text = fmt.format(spread.median)
    if spread.low != spread.high:
        text += f" ({fmt.format(spread.low)}–{fmt.format(spread.high)})"
    if spread.count < runs:
        text += f" [{spread.count}/{runs} runs]"
    return text


def _doc(results: list[Any]) -> dict[str, Any]:
    from dataclasses import asdict

    from deploy.analysis.compare import METRICS

    first = results[0]
    return {"scenario": first.scenario.name, "seeds": list(first.seeds),
            "body_radius": first.scenario.body.radius,
            "laws": {r.law: {key: {**asdict(r.spread(key)),
                                   "values": [getattr(run, key) for run in r.runs]}
                             for key, _, _ in METRICS} for r in results}}


def _table(results: list[Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    from deploy.analysis.compare import METRICS

    first = results[0]
    table = Table(title=f"tfa compare {first.scenario.name}: {len(first.seeds)} seeds "
                        f"({first.seeds[0]}..{first.seeds[-1]}), median (min–max)")
    table.add_column("metric", style="bold")
    for r in results:
        table.add_column(r.law, justify="right")
    for key, label, fmt in METRICS:
        table.add_row(label, *[_cell(r, key, fmt) for r in results])
    console = Console(width=160)
    console.print(table)
    console.print(f"body radius {first.scenario.body.radius:g} (collisions: pairs closer than "
                  "2·radius, every tick); safety, order, union, deviation energy as tfa report "
                  "(world.swarm_metrics); lattice: pairs closer than 1.2·d_u, for every law "
                  "alike.", style="dim")


def run(args: argparse.Namespace) -> int:
    from deploy.analysis.compare import check_laws, compare

    laws = check_laws(args.laws)
    if args.seeds < 1 or args.first_seed < 0:
        raise ConfigError(f"--seeds must be >= 1 and --first-seed >= 0, got {args.seeds}, "
                          f"{args.first_seed}")
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))

    def note(law: str, seed: int) -> None:
        if sys.stderr.isatty() and not args.json:
            print(f"\r{law} seed {seed} ...", end="", file=sys.stderr, flush=True)

    results = compare(args.scenario, laws, seeds, args.overrides, args.duration, note)
    if sys.stderr.isatty() and not args.json:
        print("\r" + " " * 40 + "\r", end="", file=sys.stderr)
    if args.json:
        print(json.dumps(_doc(results), indent=1))
    else:
        _table(results)
    if args.png:
        from deploy.view.compare_figure import compare_figure
        from deploy.view.plots import save

        out = save(compare_figure(results, f"{results[0].scenario.name}: "
                                           f"{len(seeds)} seeds per law"), args.png)
        if not args.json:
            print(f"wrote {out}")
    return 0
