"""``tfa bench sim|spawn``: benchmarks that print figures (never timed unit tests)."""

from __future__ import annotations

import argparse
import importlib

HELP = "benchmarks of the batch simulator and of the process runtime"
EXAMPLE = "  tfa bench sim --sizes 1000 10000 100000\n  tfa bench spawn --n 20 100 200"

#: target -> module with ``HELP``, ``add_arguments(parser)`` and ``run(args) -> int``.
TARGETS = {"sim": "deploy.bench.sim", "spawn": "deploy.bench.spawn"}
#: target -> the examples under its ``--help``.
EXAMPLES = {
    "sim": ("  tfa bench sim                              # N = 1e3, 1e4, 1e5\n"
            "  tfa bench sim --sizes 1000 1000000 --repeat 1\n"
            "  tfa bench sim --sizes 10000 --density 40 --baseline-n 100"),
    "spawn": ("  tfa bench spawn --n 20                     # 20 agent processes, 10 s\n"
              "  tfa bench spawn --n 20 100 200 --duration 20 --json\n"
              "  tfa bench spawn --n 100 --rate 3 --agent-nice 5"),
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="target", required=True, metavar="{sim,spawn}")
    for target, module in TARGETS.items():
        mod = importlib.import_module(module)
        mod.add_arguments(sub.add_parser(
            target, help=mod.HELP, description=mod.HELP,
            epilog=f"example:\n{EXAMPLES[target]}",
            formatter_class=argparse.RawDescriptionHelpFormatter))


def run(args: argparse.Namespace) -> int:
    return int(importlib.import_module(TARGETS[args.target]).run(args) or 0)
