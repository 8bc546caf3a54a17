"""The one place that turns command-line flags into a ``zenoh.Config``.

Rules:
1. Multicast scouting is always off: peers are found through explicit endpoints only.
2. Every command that opens a session calls ``add_zenoh_arguments`` and ``session_config``.
3. The embedded default: the world is a router listening on ``DEFAULT_ENDPOINT``; agents,
   recorders and tools are clients connecting to it.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import zenoh

from protocol.errors import ConfigError

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
MODES = ("router", "peer", "client")


def add_zenoh_arguments(parser: argparse.ArgumentParser, default_mode: str) -> None:
    """Adds ``--mode/--listen/--connect/--zenoh-config/--lease`` to a command's parser."""
    group = parser.add_argument_group("zenoh")
    group.add_argument("--mode", choices=MODES, default=default_mode,
                       help=f"zenoh session mode (default: {default_mode})")
    group.add_argument("--listen", action="append", default=None, metavar="ENDPOINT",
                       help="endpoint to listen on, e.g. tcp/127.0.0.1:7447 (repeatable)")
    group.add_argument("--connect", action="append", default=None, metavar="ENDPOINT",
                       help=f"endpoint to connect to (repeatable; default {DEFAULT_ENDPOINT} "
                            f"for clients)")
    group.add_argument("--zenoh-config", type=Path, default=None, metavar="FILE",
                       help="a zenoh JSON5 config file, applied before the flags above")
    group.add_argument("--lease", type=float, default=None, metavar="SECONDS",
                       help="transport lease: how soon peers notice this process froze")


def session_config(mode: str, listen: list[str] | None = None,
                   connect: list[str] | None = None, config_file: Path | None = None,
                   lease: float | None = None) -> zenoh.Config:
    """Builds a zenoh config.

    Args:
        mode: ``router``, ``peer`` or ``client``.
        listen: Endpoints to listen on. A router with none listens on ``DEFAULT_ENDPOINT``.
        connect: Endpoints to connect to. A client with none connects to ``DEFAULT_ENDPOINT``.
        config_file: A JSON5 zenoh config to start from.
        lease: Transport lease in seconds (zenoh's ``transport/link/tx/lease``).

    Raises:
        ConfigError: for an unknown mode, a bad endpoint or an unreadable config file.
    """
    if mode not in MODES:
        raise ConfigError(f"zenoh mode must be one of {MODES}, got {mode!r}")
    try:
        conf = zenoh.Config.from_file(str(config_file)) if config_file else zenoh.Config()
    except Exception as exc:  # zenoh raises ZError with a message
        raise ConfigError(f"zenoh config {config_file}: {exc}") from None
    if mode == "router" and not listen:
        listen = [DEFAULT_ENDPOINT]
    if mode == "client" and not connect:
        connect = [DEFAULT_ENDPOINT]
    try:
        conf.insert_json5("mode", json.dumps(mode))
        conf.insert_json5("scouting/multicast/enabled", "false")
        if listen:
            conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
        if connect:
            conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
        if lease is not None:
            if not lease > 0:
                raise ConfigError(f"--lease must be > 0, got {lease}")
            conf.insert_json5("transport/link/tx/lease", str(int(lease * 1000)))
    except ConfigError:
        raise
    except Exception as exc:
        raise ConfigError(f"bad zenoh setting: {exc}") from None
    return conf


def config_from_args(args: argparse.Namespace) -> zenoh.Config:
    """``session_config`` from the flags of ``add_zenoh_arguments``."""
    return session_config(args.mode, args.listen, args.connect, args.zenoh_config, args.lease)
