"""``tfa spawn``: a world, N agents and a recorder from a scenario, each its own process.

Thin shell over ``deploy.launch.launcher`` (processes) and ``deploy.launch.spawn_status`` (what
is shown).
``--profile secure|tls`` adds a ``tfa router`` with the swarm's access rules and gives every
process its own identity (``deploy.security.credentials``: fresh passwords, or certificates).
Agent loss is normal (``deploy.launch.supervise``): ``--on-agent-exit continue`` (default) runs
on without an agent that exits, ``restart`` starts it again with the same id after a bounded
backoff, ``stop`` stops everything. The world's exit stops everything unless ``--snapshot FILE``
lets spawn restart it from its snapshot. A router that spawn started (``secure``, ``tls``, or
``--router`` under ``local``) and that exits is started again, the same way, after the agents'
backoff; its clients reconnect. Each event is a line; the status line counts them.
Exit status: 0 when every process running at the end stopped with code 0 (agents that exited
during the run under ``continue``/``restart``, and a world or router that exited and was
started again, do not count), 1 otherwise (and when a part's exit
stopped the swarm), 2 when start-up failed.
"""

from __future__ import annotations

import argparse
import contextlib
import signal
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING

from deploy.cli_args import add_overrides_argument, add_swarm_argument
from deploy.launch.supervise import AGENT_EXIT_POLICIES
from deploy.view.live import add_live_argument

if TYPE_CHECKING:
    from deploy.launch.spawn_status import SwarmMonitor

HELP = "start a world, N agents and a recorder from a scenario (the main job)"
EXAMPLE = ("  tfa spawn                                  # flock20: 20 robots, obstacles\n"
           "  tfa spawn flock20 --duration 30 --record run.mcap\n"
           "  tfa spawn fig5 --n 10 --seed 3 --port 7500\n"
           "  tfa spawn fig5 --n 5 --live 8765             # watch in Foxglove\n"
           "  tfa spawn fig5 --n 10 --set control.v_max=0.5 --set swarm.d_u=4\n"
           "  tfa spawn fig5 --n 3 --profile secure       # router, ACL, a password each\n"
           "  tfa spawn fig5 --n 3 --profile tls          # router, ACL, mutual TLS\n"
           "  tfa spawn fig5 --n 3 --router               # local, with a router spawn restarts")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", nargs="?", default="flock20",
                        help="scenario name or .toml path (default: flock20)")
    parser.add_argument("--n", type=int, default=None, help="number of robots")
    parser.add_argument("--duration", type=float, default=None, metavar="SECONDS",
                        help="stop after this long (default: the scenario's duration)")
    parser.add_argument("--record", type=Path, default=None, metavar="FILE",
                        help="record everything to this MCAP file (written as "
                             "NAME.part.mcap, which replaces FILE atomically once finished)")
    parser.add_argument("--seed", type=int, default=None, help="run seed")
    add_overrides_argument(parser)
    parser.add_argument("--port", type=int, default=7447,
                        help="router port on 127.0.0.1 (localhost under tls)")
    parser.add_argument("--profile", default="local", metavar="NAME",
                        help="local (default: the world is the router), secure (a router "
                             "with passwords and access rules) or tls (the same with mutual "
                             "TLS); see deploy/README.md")
    parser.add_argument("--router", action="store_true",
                        help="local: start a standalone tfa router on --port and make the "
                             "world its client, as secure and tls do, so that a router exit "
                             "is survived: spawn starts it again and every client reconnects")
    parser.add_argument("--secrets", type=Path, default=None, metavar="DIR",
                        help="secure/tls: write the users file, passwords or certificates "
                             "in DIR (mode 0700) and keep them (default: a temporary folder, "
                             "removed after a clean stop)")
    parser.add_argument("--certs", type=Path, default=None, metavar="DIR",
                        help="tls: use the certificates of 'tfa certs --out DIR' (for at "
                             "least --n robots and host localhost) instead of new ones")
    add_swarm_argument(parser)
    parser.add_argument("--logs", type=Path, default=None, metavar="DIR",
                        help="keep every agent's output in DIR (default: a temporary folder, "
                             "kept only if something failed or an agent exited during the run)")
    parser.add_argument("--agent-nice", type=int, default=0, metavar="K",
                        help="run agents at niceness +K, so that with more agents than the "
                             "cores can serve the world keeps its CPU (default 0)")
    parser.add_argument("--startup-timeout", type=float, default=None, metavar="SECONDS",
                        help="seconds for everything to be ready (default: 30 + 0.4 per robot)")
    parser.add_argument("--on-agent-exit", choices=AGENT_EXIT_POLICIES, default="continue",
                        help="when an agent exits: continue without it (default), restart it "
                             "(same id, backoff 0.5 s doubling to 8 s), or stop everything")
    parser.add_argument("--snapshot", type=Path, default=None, metavar="FILE",
                        help="the world snapshots bodies and time to FILE every second; if the "
                             "world exits, spawn restarts it from FILE and the agents resume")
    add_live_argument(parser)


def _interrupt(_signum: int, _frame: object) -> None:
    raise KeyboardInterrupt


def _ignore_stop_signals() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)


@contextlib.contextmanager
def _status(monitor: SwarmMonitor, title: str, tty: bool,
            extra: Callable[[], str]) -> Iterator[Callable[[], None]]:
    """The status shown while the swarm runs, as a tick for ``supervise.watch``: a live table on
    a terminal, else one line a second; ``extra()`` adds the supervision counts."""
    from deploy.launch.spawn_status import table

    if tty:
        from rich.live import Live

        with Live(table(monitor.snapshot(), title, extra()), refresh_per_second=2) as live:
            yield lambda: live.update(table(monitor.snapshot(), title, extra()))
        return
    next_line = time.monotonic() + 1.0

    def line() -> None:
        nonlocal next_line
        if time.monotonic() >= next_line:
            print(f"spawn: {monitor.snapshot().line()} {extra()}", flush=True)
            next_line += 1.0

    yield line


def run(args: argparse.Namespace) -> int:
    from deploy.launch.launcher import Launcher
    from deploy.launch.spawn_status import SwarmMonitor
    from deploy.launch.spec import SwarmSpec
    from deploy.launch.supervise import Supervisor, watch
    from protocol.errors import ConfigError

    if args.n is not None and args.n < 1:
        raise ConfigError(f"--n must be >= 1, got {args.n}")
    if args.duration is not None and not args.duration > 0:
        raise ConfigError(f"--duration must be > 0, got {args.duration}")
    if not 0 < args.port < 65536:
        raise ConfigError(f"--port must be in 1..65535, got {args.port}")
    if args.snapshot is not None and not args.snapshot.parent.is_dir():
        raise ConfigError(f"--snapshot {args.snapshot}: folder does not exist")
    if args.logs is not None:
        args.logs.mkdir(parents=True, exist_ok=True)
    spec = SwarmSpec(scenario=args.scenario, n=args.n, seed=args.seed, port=args.port,
                     swarm=args.swarm, record=args.record, live=args.live, log_dir=args.logs,
                     startup_timeout=args.startup_timeout, agent_nice=args.agent_nice,
                     profile=args.profile, secrets=args.secrets, certs=args.certs,
                     overrides=tuple(args.overrides), snapshot=args.snapshot,
                     router=args.router)
    launcher = Launcher(spec)  # checks the scenario and the profile; starts nothing
    signal.signal(signal.SIGTERM, _interrupt)
    tty = sys.stdout.isatty()
    duration = float(args.duration or launcher.scenario.scenario.duration)
    where = (f"world on {spec.endpoint}" if spec.profile == "local" and not spec.router else
             f"profile {spec.profile}, router on {spec.endpoint}, world")
    print(f"spawn: starting {launcher.scenario.name}: {where}, "
          f"{launcher.n} agents" + (f", recording to {args.record}" if args.record else ""),
          flush=True)
    failed: list[str] = []
    with launcher:
        assert launcher.session is not None
        creds = launcher.creds
        if creds.folder is not None:
            print(f"spawn: credentials in {creds.folder} ("
                  + ("removed after a clean stop)" if creds.temporary else "kept)"), flush=True)
        if args.live is not None:
            print(f"spawn: live view on ws://127.0.0.1:{args.live} (Foxglove: Open "
                  f"connection, Foxglove WebSocket)", flush=True)
        print(f"READY spawn n={launcher.n} port={spec.port}", flush=True)
        monitor = SwarmMonitor(launcher.session, launcher.keys, launcher.scenario,
                               lambda: len(launcher.alive))
        end = time.monotonic() + duration
        title = f"tfa spawn {launcher.scenario.name} ({launcher.n} robots)"
        supervisor = Supervisor(args.on_agent_exit)
        try:
            with _status(monitor, title, tty, supervisor.summary) as tick:
                failed = watch(launcher, end, tick, supervisor,
                               lambda text: print(f"spawn: {text}", flush=True))
        except KeyboardInterrupt:
            _ignore_stop_signals()
            print("spawn: interrupted, stopping", flush=True)
        _ignore_stop_signals()  # from here on the stop runs to its end
        monitor.close()
        if failed:
            print(f"spawn: {', '.join(failed)} exited early; stopping everything", flush=True)
        print("spawn: stopping", flush=True)
    codes = launcher.exit_codes
    bad = {name: code for name, code in codes.items() if code != 0}
    print(f"spawn: stopped {len(codes)} processes; "
          + ("all exited with code 0" if not bad else
             "non-zero exits: " + ", ".join(f"{k}={v}" for k, v in sorted(bad.items()))),
          flush=True)
    for part in launcher.parts:
        if part.name in bad:
            print(f"--- last output of {part.name}:\n{part.last_output()}", file=sys.stderr)
    logs = launcher.log_dir
    if (bad or launcher.crashed_during_run) and logs != Path() and logs.exists():
        print(f"spawn: agent logs kept in {launcher.log_dir}", file=sys.stderr)
    if bad and launcher.creds.temporary:
        print(f"spawn: credentials kept in {launcher.creds.folder}", file=sys.stderr)
    if launcher.retired:
        print(f"spawn: during the run {len(launcher.retired)} processes exited ("
              + ", ".join(f"{p.name} code {p.exit_code}" for p in launcher.retired)
              + f"); {supervisor.summary()}", flush=True)
    if args.record:
        print(f"spawn: recording written to {args.record}", flush=True)
    return 0 if not bad and not failed else 1
