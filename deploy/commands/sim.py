"""``tfa sim``: run a scenario in the batch simulator and record it to MCAP.

Rules:
1. A thin shell over ``deploy.recording.simulation`` (``world.batch.simulate`` streamed into
   an MCAP file): it parses flags, loads the scenario and prints one summary line.
2. ``--n`` and ``--duration`` become ``scenario.n`` / ``scenario.duration`` overrides, so they are
   checked like the file and the recorded scenario is the one that ran.
3. Bad input raises ``ConfigError`` (printed by the CLI without a traceback, exit 2).
4. Progress goes to stderr without ``--quiet``: a bar on a terminal, else a line every
   ``PROGRESS_EVERY`` seconds.
5. Log times start at ``--start`` (default: the fixed ``DEFAULT_START_NS``, so the same seed
   gives the same file; ``now`` for the wall clock).
"""

from __future__ import annotations

import argparse
import sys
import time
from datetime import UTC, datetime

import numpy as np

from deploy.cli_args import add_overrides_argument
from deploy.commands.progress import throttled_lines
from deploy.view.live import add_live_argument, add_live_wait_argument
from protocol.errors import ConfigError
from world.runners import check_runner
from world.scenario import load

#: Wall seconds between progress lines when stderr is not a terminal.
PROGRESS_EVERY = 10.0

HELP = "run a scenario in the vectorised batch simulator and record it to MCAP"
EXAMPLE = ("  tfa sim fig9b --seed 3 --out fig9b.mcap\n"
           "  tfa sim flock20 --n 100000 --set 'swarm.box_size=[1400.0, 1400.0]' \\\n"
           "      --duration 5 --record-every 10 --out big.mcap\n"
           "  tfa sim fig5 --set swarm.d_u=4 --set control.v_max=2 --out fig5.mcap\n"
           "  tfa sim fig9b --live 8765 --live-wait --out fig9b.mcap   # Foxglove: "
           "ws://127.0.0.1:8765\n"
           "  tfa sim fig9b --start 2026-03-01T12:00:00Z --out fig9b.mcap   # log time origin")


def start_time(text: str) -> int:
    """An argparse ``type`` for ``--start``: ISO 8601 (UTC unless it says) or ``now``, as ns
    since the Unix epoch."""
    if text == "now":
        return time.time_ns()
    try:
        when = datetime.fromisoformat(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not an ISO 8601 time (e.g. 2026-01-01T00:00:00Z) or 'now'") from None
    if when.tzinfo is None:
        when = when.replace(tzinfo=UTC)
    since = when - datetime(1970, 1, 1, tzinfo=UTC)
    ns = ((since.days * 86_400 + since.seconds) * 1_000_000 + since.microseconds) * 1000
    if not 0 <= ns < 2**63 - 10**18:  # room for runs of up to 30 years
        raise argparse.ArgumentTypeError(f"{text!r} is before 1970 or too far ahead")
    return ns


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", help="scenario name (e.g. fig9b) or path to a .toml file")
    parser.add_argument("--out", required=True, metavar="RUN.mcap",
                        help="MCAP file to write (replaced atomically once finished)")
    parser.add_argument("--seed", type=int, default=None,
                        help="seed of every random draw (default: the scenario's seed)")
    parser.add_argument("--n", type=int, default=None, help="number of robots (scenario.n)")
    parser.add_argument("--duration", type=float, default=None,
                        help="simulated seconds (scenario.duration)")
    add_overrides_argument(parser)
    parser.add_argument("--record-every", type=int, default=1, metavar="K",
                        help="record every K-th tick (and always the first and last)")
    parser.add_argument("--start", type=start_time, default=None, metavar="WHEN",
                        help="log time of world time 0: ISO 8601 (UTC unless it says) or "
                             "'now' (default 2026-01-01T00:00:00Z, so a seed always gives "
                             "the same file)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar or lines")
    add_live_argument(parser)
    add_live_wait_argument(parser)


def _overrides(args: argparse.Namespace) -> list[str]:
    extra = list(args.overrides)
    if args.n is not None:
        extra.append(f"scenario.n={args.n}")
    if args.duration is not None:
        if not np.isfinite(args.duration):
            raise ConfigError(f"--duration must be a finite number > 0, got {args.duration}")
        extra.append(f"scenario.duration={args.duration!r}")
    return extra


def run(args: argparse.Namespace) -> int:
    from deploy.recording.simulation import DEFAULT_START_NS, record_simulation

    if args.record_every < 1:
        raise ConfigError(f"--record-every must be >= 1, got {args.record_every}")
    scen = load(args.scenario, _overrides(args))
    check_runner(scen, "batch")  # before the file is created
    seed = int(scen.scenario.seed if args.seed is None else args.seed)
    if not 0 <= seed < 2**63:
        raise ConfigError(f"--seed must be a non-negative integer, got {seed}")
    if args.live_wait and args.live is None:
        raise ConfigError("--live-wait needs --live")
    tty = sys.stderr.isatty()
    total = float(scen.scenario.duration)
    wait = " once a viewer subscribes" if args.live_wait else ""
    done = record_simulation(
        scen, seed, args.out, args.record_every, args.live,
        progress=not args.quiet and tty,
        on_live=lambda url: print(f"tfa sim: live view on {url} (paced at real time; "
                                  f"starts{wait or ' now'})", flush=True),
        start_ns=DEFAULT_START_NS if args.start is None else args.start,
        wait_viewer=args.live_wait,
        on_progress=None if args.quiet or tty else throttled_lines(
            lambda t, wall: f"tfa sim: t={t:.1f}/{total:g} s ({100 * t / total:.0f}%), "
                            f"wall {wall:.0f} s", PROGRESS_EVERY))
    centroid = done.final.pos.mean(axis=0)
    print(f"tfa sim: {scen.name} seed={seed} n={scen.n} ticks={done.ticks} t={done.final.t:.2f}s "
          f"states={done.messages} centroid=({centroid[0]:.2f}, {centroid[1]:.2f}) "
          f"wall={done.wall:.2f}s ({scen.n * done.ticks / max(done.wall, 1e-9):.3g} "
          f"robot-steps/s) -> {args.out}")
    return 0
