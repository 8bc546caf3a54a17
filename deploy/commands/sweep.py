"""``tfa sweep``: the batch simulator over a grid of scenario values times seeds, in parallel.

Rules:
1. A thin shell over ``deploy.sweep``: the plan is validated before any run starts (bad input:
   one line, exit 2), then ``execute`` runs what is not yet in ``--out`` and ``tables`` writes
   the runs table, the summary and the plots.
2. Progress goes to stderr: a bar with ETA on a terminal, else a line every ``--every`` s.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from deploy.cli_args import add_overrides_argument

HELP = "run the batch simulator over a grid of scenario values times seeds, in parallel"
EXAMPLE = ("  tfa sweep fig6 --seeds 100 --grid swarm.d_u=2,3,4 --out sweeps/fig6-du\n"
           "  tfa sweep fig6 --seeds 20 --grid scenario.n=5,10,20 \\\n"
           "      --grid control.speed_model='constant','proportional' --out sweeps/n\n"
           "  tfa sweep fig5 --seeds 50 --grid sensor.noise_std=0.05,0.25,0.5 --out s \\\n"
           "      --scheduler tcp://10.0.0.1:8786     # on a Dask distributed cluster\n"
           "  (run the same command again to resume a killed sweep from --out)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", help="scenario name (e.g. fig6) or path to a .toml file")
    parser.add_argument("--seeds", type=int, required=True, metavar="K",
                        help="seeds per grid point: first-seed .. first-seed + K - 1")
    parser.add_argument("--first-seed", type=int, default=0, metavar="S")
    parser.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2,...",
                        help="a scenario key and its values (TOML); repeat for a product")
    add_overrides_argument(parser)
    parser.add_argument("--duration", type=float, default=None, metavar="SECONDS",
                        help="simulated seconds per run (default: the scenario's)")
    parser.add_argument("--out", type=Path, required=True, metavar="DIR",
                        help="sweep folder: runs/, runs.csv, summary.*, plots/ (resumable)")
    parser.add_argument("--format", default="csv", choices=("csv", "parquet"),
                        help="the runs table's format (parquet needs pyarrow)")
    parser.add_argument("--workers", type=int, default=None, metavar="K",
                        help="local processes (default: one per core)")
    parser.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                        help="run on this Dask distributed scheduler instead of local cores")
    parser.add_argument("--chunk", type=int, default=10, metavar="K",
                        help="seeds of one grid point per task, run as one ensemble")
    parser.add_argument("--stride", type=int, default=1, metavar="K",
                        help="evaluate the metrics' curves every K ticks (1: as tfa report)")
    parser.add_argument("--every", type=float, default=10.0, metavar="SECONDS",
                        help="seconds between progress lines when stderr is not a terminal")
    parser.add_argument("--no-plots", action="store_true", help="skip the PNGs")


def run(args: argparse.Namespace) -> int:
    from deploy.sweep import execute, tables
    from deploy.sweep.plan import make_plan
    from protocol.errors import ConfigError

    if args.workers is not None and args.workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {args.workers}")
    if args.scheduler is not None and not args.scheduler.startswith(("tcp://", "tls://")):
        raise ConfigError(f"--scheduler must be tcp://HOST:PORT, got {args.scheduler!r}")
    if args.scheduler is not None and args.workers is not None:
        raise ConfigError("--workers counts local processes; with --scheduler the cluster's "
                          "own workers run the sweep, so give one or the other")
    if not (math.isfinite(args.every) and args.every > 0):
        raise ConfigError(f"--every must be a finite number of seconds > 0, got {args.every}")
    tables.check_format(args.format)
    plan = make_plan(args.scenario, args.grid, args.seeds, list(args.overrides),
                     args.duration, args.stride, args.first_seed)

    def say(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    where = args.scheduler or f"{args.workers or 'all'} local cores"
    say(f"sweep: {plan.spec}: {len(plan.points)} grid points x {len(plan.seeds)} seeds = "
        f"{plan.runs} runs on {where} -> {args.out}")
    ran = execute.execute(plan, args.out, workers=args.workers, scheduler=args.scheduler,
                          chunk=args.chunk, tty=sys.stderr.isatty(), say=say, every=args.every)
    rows = tables.ordered(plan, execute.finished(args.out))
    path = tables.write_runs(rows, args.out, args.format)
    tables.write_summary(plan, rows, args.out)
    plots = [] if args.no_plots else tables.write_plots(plan, rows, args.out)
    print(f"tfa sweep: {len(rows)} runs ({ran} new) -> {path}, {args.out / 'summary.md'}, "
          f"{len(plots)} plots")
    return 0
