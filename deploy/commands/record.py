"""``tfa record``: record every message of a swarm to MCAP (thin shell over
``deploy.recording.recorder``).

Prints ``READY record out=<path> partial=<partial path>`` once subscribed (the file is written
as its partial file until it is finished, so a SIGKILL leaves that file, which ``tfa recover``
rebuilds); finalises the file on SIGINT or SIGTERM,
printing ``FINAL record out=<path> messages=<count>``. Exits 0 when every message was written,
1 when some could not be (their count and first problems go to stderr), and 2 when the file
cannot be finished (e.g. a full disk; the message names ``tfa recover``).
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from pathlib import Path

from deploy.cli_args import add_swarm_argument
from deploy.view.live import add_live_argument
from deploy.zenoh.config import add_zenoh_arguments, config_from_args

HELP = "record every message of a swarm to MCAP"
EXAMPLE = ("  tfa record --out run.mcap --swarm default --connect tcp/127.0.0.1:7447\n"
           "  tfa record --out run.mcap --live 8765   # also serve it to Foxglove")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, required=True, metavar="FILE",
                        help="the MCAP file to write (written as NAME.part.mcap, which "
                             "replaces FILE atomically once finished)")
    add_swarm_argument(parser)
    add_live_argument(parser)
    add_zenoh_arguments(parser, "client")


def run(args: argparse.Namespace) -> int:
    from deploy.recording.recorder import Recorder
    from protocol.errors import ConfigError

    if not args.out.parent.is_dir():
        raise ConfigError(f"--out {args.out}: folder {args.out.parent} does not exist")
    stop = threading.Event()

    def handler(_signum: int, _frame: object) -> None:
        threading.Thread(target=stop.set, daemon=True).start()  # Event locks are not reentrant

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    rec = Recorder(args.out, args.swarm, config_from_args(args), live=args.live)
    try:
        with rec:
            live = f" live=ws://127.0.0.1:{args.live}" if args.live is not None else ""
            print(f"READY record out={args.out} partial={rec.partial}{live}", flush=True)
            # Timed waits: a signal may land on a Zenoh thread, and the Python handler then
            # only runs once the main thread is back in the interpreter; an untimed wait never
            # returns.
            while not stop.wait(0.25):
                pass
    finally:  # also when the file cannot be finished (a RecordingError, reported by the CLI)
        for error in rec.errors:
            print(f"tfa record: warning: {error}", file=sys.stderr)
        if rec.failed:
            print(f"tfa record: error: {rec.failed} messages could not be written to "
                  f"{args.out}", file=sys.stderr)
    print(f"FINAL record out={args.out} messages={rec.written}", flush=True)
    return 1 if rec.failed else 0
