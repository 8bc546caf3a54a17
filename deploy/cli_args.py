"""Flags shared by several ``tfa`` commands, defined once.

Rules:
1. Each helper validates at parse time, so a bad value is an argparse error (usage line,
   exit 2, no traceback) before any process, session or file is opened.
2. Imports stay light: ``tfa agent`` parses its flags with this module.
"""

from __future__ import annotations

import argparse

from protocol.errors import ProtocolError
from protocol.keys import check_swarm


def swarm_name(text: str) -> str:
    """An argparse ``type`` for swarm names: ``[A-Za-z0-9_-]{1,64}``, as in every key."""
    try:
        return check_swarm(text)
    except ProtocolError as exc:
        raise argparse.ArgumentTypeError(exc.detail) from None


def add_overrides_argument(parser: argparse.ArgumentParser) -> None:
    """Adds ``--set SECTION.KEY=VALUE`` (repeatable) into ``args.overrides``."""
    parser.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                        dest="overrides", help="override a scenario value (repeatable)")


def add_swarm_argument(parser: argparse.ArgumentParser) -> None:
    """Adds ``--swarm NAME`` (default ``default``), validated as in every key."""
    parser.add_argument("--swarm", default="default", type=swarm_name,
                        help="swarm name (default: default)")
