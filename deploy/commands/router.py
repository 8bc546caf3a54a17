"""``tfa router``: a standalone Zenoh router (a router-mode session; no zenohd binary).

Rules:
1. A thin shell: flags -> ``zenoh.Config`` (``deploy.zenoh.config``) -> an open session held
   until SIGINT or SIGTERM, then closed; exit code 0.
2. ``--profile secure`` adds user/password authentication (``--users FILE``, a ``user:password``
   dictionary) and the swarm's access-control rules from ``deploy.security.acl`` (``--swarm``,
   ``--n``).
   ``--profile tls`` adds the same rules keyed on certificate common names (``--certs DIR``;
   the router's own certificate is ``DIR/router.pem`` unless ``--user`` names another).
3. Prints exactly one ``READY router profile=<p> listen=<endpoints>`` line once the session is
   open.
"""

from __future__ import annotations

import argparse
import signal
import threading
from types import FrameType

from deploy.cli_args import swarm_name
from deploy.zenoh.config import DEFAULT_ENDPOINT, add_zenoh_arguments, config_from_args
from protocol.errors import ConfigError

HELP = "run a standalone Zenoh router (profiles local, secure or tls; no zenohd needed)"
EXAMPLE = ("  tfa router --listen tcp/0.0.0.0:7447\n"
           "  tfa router --profile secure --swarm default --n 20 --users users.txt "
           "--listen tcp/0.0.0.0:7447")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--swarm", default="default", type=swarm_name,
                        help="swarm whose access rules the secure profile enforces")
    parser.add_argument("--n", type=int, default=None,
                        help="number of robots (ids 0..n-1) the secure profile admits")
    parser.add_argument("--users", default=None, metavar="FILE",
                        help="secure profile: user/password dictionary, one 'user:password' "
                             "per line (users world, recorder, robot-0 ... robot-<n-1>)")
    add_zenoh_arguments(parser, "router")


def _secure_extra(args: argparse.Namespace, by: str = "usernames") -> dict[str, object]:
    from pathlib import Path

    from deploy.security.acl import acl_config

    if args.n is None or args.n < 0:
        raise ConfigError("profile secure: give --n (the number of robots, >= 0)")
    if by == "cert_common_names":
        return {"access_control": acl_config(args.swarm, args.n, by=by)}
    if args.users is None or not Path(args.users).is_file():
        raise ConfigError(f"profile secure: --users FILE must be a file, got {args.users!r}")
    return {"transport/auth/usrpwd/dictionary_file": str(Path(args.users).resolve()),
            "access_control": acl_config(args.swarm, args.n)}


def run(args: argparse.Namespace) -> int:
    import zenoh

    if args.mode != "router":
        raise ConfigError("tfa router runs in --mode router only")
    extra = None
    if args.profile == "secure":
        extra = _secure_extra(args)
    elif args.profile == "tls":  # the router's own certificate is DIR/router.pem
        args.user = args.user or "router"
        extra = _secure_extra(args, "cert_common_names")
    conf = config_from_args(args, extra)
    listen = args.listen or [DEFAULT_ENDPOINT]
    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    try:
        session = zenoh.open(conf)
    except Exception as exc:  # a port in use, a bad endpoint: a user error
        raise ConfigError(f"cannot open the router on {','.join(listen)}: {exc}") from None
    with session:
        print(f"READY router profile={args.profile} listen={','.join(listen)}", flush=True)
        while not stop.wait(0.5):
            pass
    return 0
