"""``tfa bench sim|spawn``: benchmarks that print figures (never timed unit tests)."""

from __future__ import annotations

import argparse
import importlib

HELP = "benchmarks of the batch simulator and of the process runtime"
EXAMPLE = "  tfa bench sim --sizes 1000 10000 100000\n  tfa bench spawn --n 20 100 200"

#: target -> module with ``add_arguments(parser)`` and ``run(args) -> int``.
TARGETS = {"sim": "deploy.bench.sim", "spawn": "deploy.bench.spawn"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="target", required=True, metavar="{sim,spawn}")
    for target, module in TARGETS.items():
        mod = importlib.import_module(module)
        mod.add_arguments(sub.add_parser(target, help=mod.HELP))


def run(args: argparse.Namespace) -> int:
    return int(importlib.import_module(TARGETS[args.target]).run(args) or 0)
