"""``tfa audit run.mcap``: recompute every recorded command with its law and flag deviations.

Exit status: 0 when every robot follows the law, 1 when one deviates, 2 for a user error.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from rich.console import Console
from rich.table import Table

from deploy.analysis.audit import DEFAULT_SLACK, DEFAULT_TOL, AuditResult, audit_recording
from deploy.recording.output import write_text

HELP = "recompute every recorded command with its law and flag robots that deviate"
EXAMPLE = ("  tfa spawn flock20 --duration 20 --record run.mcap\n"
           "  tfa audit run.mcap                 # exit 1 if a robot deviates\n"
           "  tfa audit run.mcap --tol 1e-3 --json audit.json")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recording", type=Path, help="an MCAP file with sense exchanges and "
                                                     "commands (tfa spawn --record, tfa record)")
    parser.add_argument("--tol", type=float, default=DEFAULT_TOL,
                        help=f"largest allowed deviation, units/s (default {DEFAULT_TOL})")
    parser.add_argument("--slack", type=float, default=DEFAULT_SLACK,
                        help="the agent's period is left free within [P/slack, P*slack] around "
                             f"its estimate P (default {DEFAULT_SLACK})")
    parser.add_argument("--period", type=float, default=None, metavar="SECONDS",
                        help="use this control period for every robot instead of estimating "
                             "it from the command times")
    parser.add_argument("--json", type=Path, default=None, metavar="FILE",
                        help="also write the per-robot verdicts as JSON")


def _table(result: AuditResult) -> Table:
    multi = len({r.swarm for r in result.robots}) > 1
    table = Table(title=f"audit: tolerance {result.tol:g} units/s, period slack {result.slack:g}")
    for name in ("robot", "pairs", "unpaired", "period ms", "worst dev", "mean dev",
                 "bad pairs", "first bad seq", "verdict"):
        table.add_column(name, justify="left" if name in ("robot", "verdict") else "right")
    for r in result.robots:
        table.add_row(f"{r.swarm}/{r.robot}" if multi else str(r.robot), str(r.pairs),
                      str(r.unpaired), f"{r.period * 1e3:.1f}", f"{r.worst:.3g}",
                      f"{r.mean:.3g}", str(r.bad),
                      "-" if r.first_bad_seq is None else str(r.first_bad_seq),
                      "ok" if r.ok else "[bold red]DEVIATES[/]")
    return table


def run(args: argparse.Namespace) -> int:
    result = audit_recording(str(args.recording), args.tol, args.slack, args.period)
    console = Console(width=120)
    console.print(_table(result))
    bad = result.deviating
    pairs = sum(r.pairs for r in result.robots)
    verdict = ("every robot follows the law" if not bad else
               f"{len(bad)} robot(s) deviate: {', '.join(str(r.robot) for r in bad)}")
    console.print(f"audit: {len(result.robots)} robots, {pairs} pairs; {verdict}",
                  highlight=False)
    if args.json is not None:
        write_text(args.json, json.dumps([{**r.__dict__, "ok": r.ok} for r in result.robots],
                                         indent=1))
    return 0 if result.ok else 1
