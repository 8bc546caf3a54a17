"""``tfa replay run.mcap``: re-publish a recording over Zenoh at the recorded pace.

Prints ``READY replay messages=<n> span=<s>`` once the session is open (and, with
``--wait-subscribers``, matched), then ``DONE replay published=<n> late_max=<s>``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from deploy.cli_args import swarm_name
from deploy.zenoh.config import add_zenoh_arguments, config_from_args

HELP = "re-publish a recording over Zenoh at the recorded pace"
EXAMPLE = ("  tfa replay run.mcap --speed 2 --swarm again --connect tcp/127.0.0.1:7447\n"
           "  tfa replay run.mcap --mode router --listen tcp/127.0.0.1:7448   # no world needed")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recording", type=Path, help="the MCAP file to replay")
    parser.add_argument("--speed", type=float, default=1.0,
                        help="replay speed factor (default 1; 'inf' for no pacing)")
    parser.add_argument("--swarm", default=None, type=swarm_name, metavar="NAME",
                        help="publish under tfa/NAME/... instead of the recorded swarm")
    parser.add_argument("--wait-subscribers", type=float, default=0.0, metavar="SECONDS",
                        help="wait up to SECONDS for a subscriber of the first key before "
                             "starting (default 0: start at once)")
    add_zenoh_arguments(parser, "client")


def run(args: argparse.Namespace) -> int:
    import zenoh

    from deploy.recording.replay import Replayer, load_plan

    actions = load_plan(str(args.recording), args.speed, args.swarm)
    conf = config_from_args(args)
    err = Console(stderr=True)
    with zenoh.open(conf) as session, Replayer(session) as rep:
        matched = rep.wait_for_subscribers(actions, args.wait_subscribers)
        if args.wait_subscribers > 0 and not matched:
            print(f"tfa replay: warning: no subscriber after {args.wait_subscribers} s; "
                  f"replaying anyway", file=sys.stderr)
        print(f"READY replay messages={len(actions)} span={actions[-1].at:.3f}", flush=True)
        with Progress(TextColumn("replay"), BarColumn(), MofNCompleteColumn(),
                      TimeElapsedColumn(), console=err, transient=True,
                      disable=not err.is_terminal) as bar:
            task = bar.add_task("replay", total=len(actions))
            rep.run(actions, progress=lambda done: bar.update(task, completed=done))
    print(f"DONE replay published={rep.done} late_max={rep.max_late:.3f}", flush=True)
    return 0
