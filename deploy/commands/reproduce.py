"""``tfa reproduce [FIG...] --out DIR [--seeds K] [--quick]``: the paper's experiments and checks.

Rules:
1. A thin shell over ``deploy.analysis.reproduction`` (runs, checks and figures): it writes
   ``DIR/<fig>.png`` per figure and ``DIR/checks.md``, and prints each check.
2. Seeds are 0..K-1 (plus ``--seed-base``): same command, same checks.md, bit for bit.
3. Checks never bend to pass: a failing check is written as FAIL with its measured value; the
   exit status is then 1.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from deploy.analysis import reproduction as rp
from protocol.errors import ConfigError

HELP = "run the paper's experiments: a PNG per figure and a table of checks"
EXAMPLE = ("  tfa reproduce --out repro\n  tfa reproduce fig3 fig6 --out repro --seeds 200\n"
           "  tfa reproduce --out repro --quick\n"
           "exit status: 0 every check passes, 1 a check fails, 2 bad input")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("figures", nargs="*", metavar="FIG",
                        help=f"figures to reproduce (default all: {' '.join(rp.FIGURES)})")
    parser.add_argument("--out", required=True, metavar="DIR", help="folder for PNGs, checks.md")
    parser.add_argument("--seeds", type=int, default=None,
                        help="seeds per statistical check (n=3..5, n=10); default 100")
    parser.add_argument("--flock-seeds", type=int, default=None,
                        help="seeds per flocking scenario; default 10")
    parser.add_argument("--seed-base", type=int, default=0, help="first seed (default 0)")
    parser.add_argument("--quick", action="store_true",
                        help="fewer seeds (20 statistical, 3 flocking) for a fast look")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    figs = list(dict.fromkeys(args.figures or rp.FIGURES))
    unknown = [f for f in figs if f not in rp.FIGURES]
    if unknown:
        raise ConfigError(f"unknown figure {unknown[0]!r}; choose from {', '.join(rp.FIGURES)}")
    k = args.seeds if args.seeds is not None else (20 if args.quick else 100)
    kf = args.flock_seeds if args.flock_seeds is not None else (3 if args.quick else 10)
    if k < 1 or kf < 1:
        raise ConfigError("--seeds and --flock-seeds must be >= 1")
    if args.seed_base < 0:
        raise ConfigError("--seed-base must be >= 0")
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"cannot create --out {out}: {exc.strerror}") from None
    seeds = list(range(args.seed_base, args.seed_base + k))
    fseeds = list(range(args.seed_base, args.seed_base + kf))
    console = Console(stderr=True)
    bar = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                   TimeElapsedColumn(), console=console,
                   disable=args.quiet or not console.is_terminal)
    checks: list[rp.Check] = []
    with bar:
        task = bar.add_task("reproduce", total=rp.plan(figs, k, kf))

        def tick(units: int) -> None:
            bar.advance(task, units)

        for fig in figs:
            bar.update(task, description=f"reproduce {fig}")
            checks += rp.reproduce_figure(fig, out, seeds, fseeds, tick)
    argv = "tfa reproduce " + shlex.join(sys.argv[2:]) if len(sys.argv) > 2 else "tfa reproduce"
    path = rp.write_checks(out, checks, argv)
    passed = sum(c.passed for c in checks)
    for c in checks:
        mark = "[green]PASS[/]" if c.passed else "[red]FAIL[/]"
        Console().print(f"{mark} {c.claim}: {c.measured}", highlight=False)
    print(f"{passed}/{len(checks)} checks pass; wrote {path} and {len(figs)} PNG(s) in {out}")
    return 0 if passed == len(checks) else 1
