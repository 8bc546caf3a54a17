"""``tfa bridge ros2 CONFIG``: replace the world service by real ROS 2 robots (rmw_zenoh).

Rules:
1. A thin shell: config file -> ``world.ros2.bridge.BridgeService``; nothing else.
2. Prints ``READY bridge swarm=<s> n=<n> domain=<d>`` on stdout once every robot has sent a pose
   and our protocol is declared, and ``FINAL bridge stats=<json>`` when it stops.
3. SIGINT and SIGTERM stop it cleanly: a zero Twist to every robot, session closed, exit 0.
"""

from __future__ import annotations

import argparse
import json
import signal
import threading
from pathlib import Path
from types import FrameType

from protocol.errors import ConfigError

HELP = "bridge to ROS 2 robots over rmw_zenoh: 'tfa bridge ros2 CONFIG' (see deploy/bridges/)"
EXAMPLE = "  tfa bridge ros2 lab.toml      # config: deploy/bridges/README.md"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("kind", choices=["ros2"], help="the robot middleware (only ros2)")
    parser.add_argument("config", type=Path, help="the bridge's TOML config")
    parser.add_argument("--status-every", type=float, default=5.0, metavar="SECONDS",
                        help="seconds between status log lines on stderr; 0 = none")


def run(args: argparse.Namespace) -> int:
    from deploy.zenoh.config import session_config
    from world.ros2.bridge import BridgeService  # heavy imports only once the flags are fine
    from world.ros2.config import load

    if args.status_every < 0:
        raise ConfigError(f"--status-every must be >= 0, got {args.status_every}")
    config = load(args.config)
    conf = session_config(config.zenoh["mode"], listen=config.zenoh["listen"] or None,
                          connect=config.zenoh["connect"] or None)
    with BridgeService(config, conf, status_every=args.status_every) as bridge:
        def on_signal(signum: int, frame: FrameType | None) -> None:
            threading.Thread(target=bridge.stop, daemon=True).start()
        signal.signal(signal.SIGINT, on_signal)
        signal.signal(signal.SIGTERM, on_signal)
        print(f"READY bridge swarm={config.swarm} n={len(config.robots)} "
              f"domain={config.domain}", flush=True)
        while not bridge.wait(0.5):
            pass
    stats = bridge.counters.snapshot()
    print(f"FINAL bridge stats={json.dumps(stats, sort_keys=True, default=str)}", flush=True)
    return 1 if bridge.failed else 0  # the loop's traceback is already on stderr
