"""``tfa certs``: a CA and the certificates of the ``tls`` profile, in one folder.

Rules:
1. A thin shell over ``deploy.security.certs.write_certs``: writes ``ca.pem`` (and ``ca.key``),
   ``router.pem/.key``, ``world.pem/.key``, ``recorder.pem/.key`` and ``robot-<i>.pem/.key`` for
   i in 0..N-1.
2. Private keys are written with mode 0600; an existing file is never overwritten.
3. Prints one ``CERTS dir=<DIR> robots=<N> hosts=<hosts>`` line when done.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from protocol.errors import ConfigError

HELP = "create a CA and per-process certificates (CN = robot id) for the tls profile"
EXAMPLE = ("  tfa certs --out certs --robots 20\n"
           "  tfa certs --out certs --robots 20 --host router.lab --host 10.0.0.5")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, required=True, metavar="DIR",
                        help="folder to create the files in (created if missing)")
    parser.add_argument("--robots", type=int, required=True, metavar="N",
                        help="number of robot certificates (robot-0 ... robot-<N-1>)")
    parser.add_argument("--host", action="append", default=None, metavar="HOST",
                        help="a name or IP the router is reached at, put in its SAN "
                             "(repeatable; default: localhost and 127.0.0.1)")
    parser.add_argument("--days", type=int, default=365, help="validity in days (default 365)")


def run(args: argparse.Namespace) -> int:
    from deploy.security.certs import write_certs

    if args.robots < 0 or args.days < 1:
        raise ConfigError("--robots must be >= 0 and --days >= 1")
    hosts = tuple(args.host or ("localhost", "127.0.0.1"))
    write_certs(args.out, args.robots, hosts, args.days)
    print(f"CERTS dir={args.out} robots={args.robots} hosts={','.join(hosts)}", flush=True)
    return 0
