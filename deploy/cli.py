"""The ``tfa`` command line: a thin dispatcher over one module per command.

Rules:
1. Each command lives in ``deploy/commands/<name>.py`` with ``HELP`` (one line), ``EXAMPLE``
   (shown under ``--help``), ``add_arguments(parser)`` and ``run(args) -> int``.
2. Only the chosen command's module is imported, so ``tfa agent`` starts fast and small.
3. A ``TfaError`` is a user-facing failure: its message is printed, with no traceback, and the
   exit status is 2. Ctrl-C exits with 130.
   SIGINT is how every part of a swarm is stopped, so a command started with SIGINT ignored
   (a background job of a non-interactive shell inherits that) takes Python's handler back.
4. ``tfa --version`` prints ``tfa <version>`` (the installed package's version).
"""

from __future__ import annotations

import argparse
import importlib
import signal
import sys
import threading
from collections.abc import Sequence
from types import ModuleType

from protocol.errors import TfaError

#: name -> one-line summary; the module is ``deploy.commands.<name>``.
COMMANDS: dict[str, str] = {
    "sim": "run a scenario in the vectorised batch simulator and record it to MCAP",
    "report": "print the metrics of a recording and draw its trajectories",
    "compare": "run several control laws on the same scenario and seeds and compare them",
    "reproduce": "run the paper's experiments: a PNG per figure and a table of checks",
    "sweep": "run the batch simulator over a grid of scenario values times seeds, in parallel",
    "bench": "benchmarks: 'tfa bench sim' (batch simulator), 'tfa bench spawn' (processes)",
    "world": "run the world service (ground truth, sensing, physics) over Zenoh",
    "agent": "run one robot as its own process: sense, decide (the scenario's law), command",
    "spawn": "start a world, N agents and a recorder from a scenario (the main job)",
    "record": "record every message of a swarm to MCAP",
    "recover": "rebuild an MCAP recording cut off by a crash (keeps every complete record)",
    "replay": "re-publish a recording over Zenoh at the recorded pace",
    "audit": "recompute every recorded command with its law and flag robots that deviate",
    "render": "draw an animation (GIF, or MP4 with ffmpeg) of a recording in the paper's style",
    "bridge": "replace the world by ROS 2 robots over rmw_zenoh: 'tfa bridge ros2 CONFIG'",
    "router": "run a standalone Zenoh router (profiles local, secure or tls; no zenohd needed)",
    "certs": "create a CA and per-process certificates (CN = robot id) for the tls profile",
}


def _top_help() -> str:
    width = max(map(len, COMMANDS))
    lines = ["usage: tfa COMMAND [options]   (tfa COMMAND --help for each; tfa --version)", "",
             "Triangular Formation Algorithm swarms: batch simulation and robots as processes.",
             "", "commands:"]
    lines += [f"  {name:<{width}}  {text}" for name, text in COMMANDS.items()]
    lines += ["", "example:", "  tfa spawn flock20 --duration 30 --record run.mcap",
              "  tfa report run.mcap --png run.png"]
    return "\n".join(lines)


def version() -> str:
    """The installed ``tfa-swarm`` version (``unknown`` when run from a tree not installed)."""
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as installed

    try:
        return installed("tfa-swarm")
    except PackageNotFoundError:
        return "unknown"


def build_parser(name: str) -> tuple[ModuleType, argparse.ArgumentParser]:
    """The module of command ``name`` and its parser (description, examples, flags)."""
    module = importlib.import_module(f"deploy.commands.{name}")
    parser = argparse.ArgumentParser(
        prog=f"tfa {name}", description=COMMANDS[name],
        epilog=f"example:\n{module.EXAMPLE}", formatter_class=argparse.RawDescriptionHelpFormatter)
    module.add_arguments(parser)
    return module, parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``tfa`` console script; returns the exit status."""
    args = list(sys.argv[1:] if argv is None else argv)
    if (signal.getsignal(signal.SIGINT) is signal.SIG_IGN
            and threading.current_thread() is threading.main_thread()):
        signal.signal(signal.SIGINT, signal.default_int_handler)
    if args and args[0] in ("-V", "--version"):
        print(f"tfa {version()}")
        return 0
    if not args or args[0] in ("-h", "--help"):
        print(_top_help())
        return 0 if args else 2
    name, rest = args[0], args[1:]
    if name not in COMMANDS:
        print(f"tfa: unknown command {name!r}\n\n{_top_help()}", file=sys.stderr)
        return 2
    module, parser = build_parser(name)
    parsed = parser.parse_args(rest)
    try:
        return int(module.run(parsed) or 0)
    except TfaError as exc:
        print(f"tfa {name}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
