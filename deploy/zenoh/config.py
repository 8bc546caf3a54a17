"""The one place that turns command-line flags into a ``zenoh.Config``.

Rules:
1. Multicast scouting is always off: peers are found through explicit endpoints only.
2. Every command that opens a session calls ``add_zenoh_arguments`` and ``session_config``.
3. The embedded default: the world is a router listening on ``DEFAULT_ENDPOINT``; agents,
   recorders and tools are clients connecting to it.
4. ``--profile NAME`` starts from ``deploy/zenoh/NAME.json5`` (default ``local``); a
   ``--zenoh-config FILE`` replaces the profile's file; the flags always override both.
5. The ``secure`` profile: a client must name ``--user`` and ``--password-file``; a router
   needs its authentication and access-control sections (``extra``), which ``tfa router``
   builds with ``deploy.security.acl``.
6. The ``tls`` profile: every process names ``--certs DIR`` (from ``tfa certs``) and its
   identity ``--user NAME``, and uses ``DIR/ca.pem``, ``DIR/NAME.pem`` and ``DIR/NAME.key``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import zenoh

from protocol.errors import ConfigError

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
MODES = ("router", "peer", "client")
PROFILE_DIR = Path(__file__).resolve().parent
DEFAULT_PROFILE = "local"


def profiles() -> list[str]:
    """The names of the profiles in ``deploy/zenoh/`` (``local``, ``secure``, ...)."""
    return sorted(p.name[:-len(".json5")] for p in PROFILE_DIR.glob("*.json5"))


def profile_path(name: str) -> Path:
    """The JSON5 file of profile ``name``; raises ConfigError for an unknown profile."""
    if name not in profiles():
        raise ConfigError(f"unknown zenoh profile {name!r}; known: {', '.join(profiles())}")
    return PROFILE_DIR / f"{name}.json5"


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
    group.add_argument("--profile", default=DEFAULT_PROFILE, metavar="NAME",
                       help=f"deployment profile, deploy/zenoh/NAME.json5 "
                            f"(default: {DEFAULT_PROFILE}; see deploy/README.md)")
    group.add_argument("--user", default=None, metavar="NAME",
                       help="user name for zenoh user/password authentication")
    group.add_argument("--password-file", type=Path, default=None, metavar="FILE",
                       help="file holding the password of --user (first line)")
    group.add_argument("--certs", type=Path, default=None, metavar="DIR",
                       help="tls profile: the folder of 'tfa certs' (--user names the "
                            "certificate)")


def read_password(path: Path) -> str:
    """The first line of ``path``, stripped; raises ConfigError if unreadable or empty."""
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except OSError as exc:
        raise ConfigError(f"--password-file {path}: {exc.strerror or exc}") from None
    if not lines or not lines[0].strip():
        raise ConfigError(f"--password-file {path}: empty")
    return lines[0].strip()


def _tls_paths(certs: Path | None, name: str | None) -> dict[str, str]:
    """The tls section for identity ``name`` from a ``tfa certs`` folder (checked to exist)."""
    if certs is None or name is None:
        raise ConfigError("profile tls: give --certs DIR and --user NAME (the certificate)")
    paths = {"root_ca_certificate": certs / "ca.pem", "connect_certificate": certs / f"{name}.pem",
             "connect_private_key": certs / f"{name}.key"}
    paths |= {"listen_certificate": paths["connect_certificate"],
              "listen_private_key": paths["connect_private_key"]}
    missing = sorted({str(p) for p in paths.values() if not p.is_file()})
    if missing:
        raise ConfigError(f"profile tls: missing {', '.join(missing)} (make them with tfa certs)")
    return {k: str(p.resolve()) for k, p in paths.items()}


def session_config(mode: str, listen: list[str] | None = None,
                   connect: list[str] | None = None, config_file: Path | None = None,
                   lease: float | None = None, profile: str = DEFAULT_PROFILE,
                   user: str | None = None, password: str | None = None,
                   extra: dict[str, object] | None = None,
                   certs: Path | None = None) -> zenoh.Config:
    """Builds a zenoh config.

    Args:
        mode: ``router``, ``peer`` or ``client``.
        listen: Endpoints to listen on. A router with none listens on ``DEFAULT_ENDPOINT``.
        connect: Endpoints to connect to. A client with none connects to ``DEFAULT_ENDPOINT``.
        config_file: A JSON5 zenoh config to start from.
        lease: Transport lease in seconds (zenoh's ``transport/link/tx/lease``).
        profile: A profile name in ``deploy/zenoh/`` (used when ``config_file`` is None).
        user: User name for user/password authentication (with ``password``).
        password: The password of ``user``.
        extra: More config sections, path -> JSON value (e.g. ``{"access_control": {...}}``),
            inserted after the file and before the flags.
        certs: The ``tfa certs`` folder (tls profile); ``user`` names the certificate.

    Raises:
        ConfigError: for an unknown mode or profile, a bad endpoint, an unreadable config file,
            or a secure profile without its credentials.
    """
    if mode not in MODES:
        raise ConfigError(f"zenoh mode must be one of {MODES}, got {mode!r}")
    base = config_file if config_file else profile_path(profile)
    if (user is None) != (password is None) and profile != "tls":
        raise ConfigError("--user and --password-file go together")
    tls = _tls_paths(certs, user) if profile == "tls" and config_file is None else {}
    if profile == "secure" and config_file is None:
        if mode == "router" and not extra:
            raise ConfigError("profile secure: run the router with 'tfa router --profile secure'"
                              " (it adds the users and the access rules); others are clients")
        if mode != "router" and user is None:
            raise ConfigError("profile secure: give --user and --password-file")
    if tls and mode == "router" and not extra:
        raise ConfigError("profile tls: run the router with 'tfa router --profile tls'")
    try:
        conf = zenoh.Config.from_file(str(base))
    except Exception as exc:  # zenoh raises ZError with a message
        raise ConfigError(f"zenoh config {base}: {exc}") from None
    if mode == "router" and not listen:
        listen = [DEFAULT_ENDPOINT]
    if mode == "client" and not connect:
        connect = [DEFAULT_ENDPOINT]
    try:
        conf.insert_json5("mode", json.dumps(mode))
        conf.insert_json5("scouting/multicast/enabled", "false")
        for path, value in (extra or {}).items():
            conf.insert_json5(path, json.dumps(value))
        for path, value in tls.items():
            conf.insert_json5(f"transport/link/tls/{path}", json.dumps(value))
        if user is not None and password is not None:
            conf.insert_json5("transport/auth/usrpwd/user", json.dumps(user))
            conf.insert_json5("transport/auth/usrpwd/password", json.dumps(password))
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


def config_from_args(args: argparse.Namespace,
                     extra: dict[str, object] | None = None,
                   certs: Path | None = None) -> zenoh.Config:
    """``session_config`` from the flags of ``add_zenoh_arguments``.

    Args:
        args: The parsed flags; ``extra`` as in ``session_config``.
    """
    password_file = getattr(args, "password_file", None)
    password = read_password(password_file) if password_file is not None else None
    return session_config(args.mode, args.listen, args.connect, args.zenoh_config, args.lease,
                          profile=getattr(args, "profile", DEFAULT_PROFILE),
                          user=getattr(args, "user", None), password=password, extra=extra,
                          certs=getattr(args, "certs", None))
