"""``tfa agent``: one robot as its own process (thin shell over ``agents.process``).

Prints ``READY agent id=<id>`` once its liveliness token is declared and the first sense reply
has arrived. Exits 0 on SIGINT or SIGTERM after closing its session.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
from pathlib import Path

from deploy.cli_args import add_swarm_argument
from deploy.zenoh.config import add_zenoh_arguments, config_from_args

HELP = "run one robot as its own process: sense, decide (the scenario's law), command"
EXAMPLE = ("  tfa agent --id 3 --swarm default --connect tcp/127.0.0.1:7447\n"
           "  tfa agent --id 0 --scenario flock20 --seed 7 --timing agent0.json")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--id", type=int, required=True, dest="robot_id",
                        help="robot id (non-negative integer)")
    add_swarm_argument(parser)
    parser.add_argument("--scenario", default=None, metavar="FILE_OR_NAME",
                        help="read control parameters from this scenario instead of the world's")
    parser.add_argument("--seed", type=int, default=0,
                        help="run seed; with the id it draws rate, phase and jitter")
    parser.add_argument("--sense-timeout", type=float, default=None, metavar="SECONDS",
                        help="sense query timeout (default: half the agent's period)")
    parser.add_argument("--connect-wait", type=float, default=30.0, metavar="SECONDS",
                        help="when started before the world, keep trying to reach its router "
                             "this long (default 30; 0 tries once)")
    parser.add_argument("--timing", type=Path, default=None, metavar="FILE",
                        help="write per-tick timing (JSON, with raw per-tick arrays) on exit")
    parser.add_argument("--report-timing", action="store_true",
                        help="print a timing summary (JSON) to stderr on exit")
    add_zenoh_arguments(parser, "client")


def stop_on_signals(stop: threading.Event) -> None:
    """Sets ``stop`` on SIGINT and SIGTERM (from a helper thread: Event locks are not
    reentrant, and a handler runs on the main thread, which may hold one)."""
    def handler(_signum: int, _frame: object) -> None:
        threading.Thread(target=stop.set, daemon=True).start()
    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)


def run(args: argparse.Namespace) -> int:
    from agents.process import Agent, AgentOptions
    from protocol.errors import ConfigError, RecordingError
    from world.scenario import load, parse

    local = load(args.scenario).robot_config() if args.scenario else None
    try:
        options = AgentOptions(robot_id=args.robot_id, swarm=args.swarm, seed=args.seed,
                               config=local,
                               read_config=lambda text, label: parse(text, label).robot_config(),
                               sense_timeout=args.sense_timeout,
                               connect_wait=args.connect_wait)
    except ValueError as exc:  # a bad id or swarm is a ProtocolError, printed as it is
        raise ConfigError(str(exc)) from None
    stop = threading.Event()
    stop_on_signals(stop)
    config = config_from_args(args)
    with Agent(options, config, say=lambda line: print(line, flush=True), stop=stop) as agent:
        log = agent.run(stop)
    if log is not None:
        if args.timing is not None:
            report = {"id": args.robot_id, "rate_hz": 1.0 / log.period,
                      **log.summary(raw=True), "rejected": dict(agent.rejected)}
            from deploy.recording.output import write_text

            try:
                write_text(args.timing, json.dumps(report))
            except RecordingError as exc:
                raise ConfigError(f"--timing: {exc}") from None
        if args.report_timing:
            print(json.dumps({"id": args.robot_id, **log.summary(),
                              "rejected": dict(agent.rejected)}), file=sys.stderr)
    return 0
