"""``tfa world``: run the world service (ground truth, sensing, physics) over Zenoh.

Rules:
1. A thin shell: flags -> scenario -> ``world.service.WorldService``; nothing else.
2. ``--snapshot FILE`` writes ``world.snapshot`` files (a scenario that resumes the bodies).
3. Prints exactly one ``READY world swarm=<s> n=<n> listen=<endpoints>`` line on stdout once
   everything is declared, and ``FINAL world stats=<json>`` when it stops.
4. SIGINT and SIGTERM stop it cleanly: session closed, final counters printed, exit code 0;
   a physics loop that failed (a bug, its traceback logged) ends it with exit code 1.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
from pathlib import Path
from types import FrameType

from deploy.cli_args import add_overrides_argument, add_swarm_argument
from deploy.zenoh.config import DEFAULT_ENDPOINT, add_zenoh_arguments, config_from_args
from protocol.errors import ConfigError
from world import scenario as scenarios

HELP = "run the world service (ground truth, sensing, physics) over Zenoh"
EXAMPLE = ("  tfa world flock20                       # router on tcp/127.0.0.1:7447\n"
           "  tfa world fig5 --swarm s1 --n 50 --seed 3 --listen tcp/127.0.0.1:7500")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", nargs="?", default="flock20",
                        help="scenario name or .toml path (default: flock20)")
    add_swarm_argument(parser)
    parser.add_argument("--n", type=int, default=None, help="number of robots (default: the "
                                                             "scenario's scenario.n)")
    parser.add_argument("--seed", type=int, default=None,
                        help="seed of start positions and sensor model (default: scenario.seed)")
    add_overrides_argument(parser)
    parser.add_argument("--status-every", type=float, default=5.0, metavar="SECONDS",
                        help="seconds between status log lines on stderr; 0 = none")
    parser.add_argument("--snapshot", type=Path, default=None, metavar="FILE",
                        help="write the bodies' positions as a scenario file (resume with "
                             "'tfa world FILE'), on exit and every --snapshot-every seconds")
    parser.add_argument("--snapshot-every", type=float, default=0.0, metavar="SECONDS",
                        help="seconds between snapshots (default 0: only on exit)")
    add_zenoh_arguments(parser, "router")


def run(args: argparse.Namespace) -> int:
    from world.service import WorldService  # heavy imports only once the flags are fine

    overrides = list(args.overrides)
    if args.n is not None:
        overrides.append(f"scenario.n={args.n}")
    if args.seed is not None:  # so that WorldInfo's scenario text names the run's seed
        overrides.append(f"scenario.seed={args.seed}")
    scen = scenarios.load(args.scenario, overrides)
    seed = int(scen.scenario.seed)
    if args.status_every < 0:
        raise ConfigError(f"--status-every must be >= 0, got {args.status_every}")
    if args.snapshot_every < 0 or (args.snapshot_every and args.snapshot is None):
        raise ConfigError("--snapshot-every needs --snapshot FILE and must be >= 0")
    if args.snapshot is not None and not args.snapshot.parent.is_dir():
        raise ConfigError(f"--snapshot {args.snapshot}: folder does not exist")
    conf = config_from_args(args)
    listen = args.listen or ([DEFAULT_ENDPOINT] if args.mode == "router" else [])
    with WorldService(scen, args.swarm, seed, conf, status_every=args.status_every,
                      snapshot=args.snapshot, snapshot_every=args.snapshot_every) as world:
        def on_signal(signum: int, frame: FrameType | None) -> None:
            # Not world.stop() here: the handler runs on the main thread, which may be inside
            # the Event's (non-reentrant) lock in world.wait(); a helper thread sets it.
            threading.Thread(target=world.stop, daemon=True).start()
        signal.signal(signal.SIGINT, on_signal)
        signal.signal(signal.SIGTERM, on_signal)
        print(f"READY world swarm={args.swarm} n={scen.n} listen={','.join(listen) or '-'}",
              flush=True)
        while not world.wait(0.5):
            pass
        print(f"world: final {world.status_line()}", file=sys.stderr, flush=True)
        stats = {**world.counters.snapshot(), **world.extra_stats()}
    print(f"FINAL world stats={json.dumps(stats, sort_keys=True)}", flush=True)
    return 1 if world.failed else 0  # the loop's traceback is already on stderr
