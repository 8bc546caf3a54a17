"""Simulated kinematic robots behind a ROS 2 bridge: Odometry out, Twist in, over rmw_zenoh keys.

Run as ``python -m tests.ros2_sim CONFIG --connect EP [--seed S]``: one process, one Zenoh
client session, every robot of the bridge config. Prints ``READY ros2_sim n=<n>`` once declared.

Rules:
1. Kinematics only: a unicycle integrates ``x += v cos(th) dt, y += v sin(th) dt, th += w dt``
   from its body Twist; a holonomic robot moves by its body (vx, vy) rotated by its heading.
2. A robot whose last Twist is older than ``cmd_timeout`` stops (as TurtleBot firmware does).
3. Start positions are the scenario's (``world.core.start_positions``), headings seeded.
4. Poses go out on each robot's ``pose_topic`` as its ``pose_type`` (Odometry or PoseStamped),
   with rmw_zenoh's attachment; the sim also declares its node and MP/MS tokens.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from deploy.zenoh.config import session_config
from world.core import start_positions
from world.ros2 import cdr
from world.ros2.config import BridgeConfig, load
from world.ros2.keys import Node, encode_attachment, gid_of, topic_key


def open_retrying(conf: zenoh.Config, wait: float) -> zenoh.Session:
    """Opens a session, retrying for ``wait`` s while the router is not up yet (robots and
    bridge start in any order, as in a lab)."""
    deadline = time.monotonic() + wait
    while True:
        try:
            return zenoh.open(conf)
        except zenoh.ZError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)  # retry pacing of an unreachable router, not a readiness wait


class SimRobots:
    """Every robot of a bridge config, simulated; a context manager.

    Args:
        config: The bridge config (topics, drive kinds, scenario for start positions).
        conf: Zenoh client config.
        seed: Seed of the start positions and headings.
        dt: Integration step and pose period, s.
        cmd_timeout: Twist age after which a robot stops, s.
    """

    def __init__(self, config: BridgeConfig, conf: zenoh.Config, seed: int, dt: float = 0.01,
                 cmd_timeout: float = 0.5, connect_wait: float = 30.0) -> None:
        self.connect_wait = connect_wait
        self.config = config
        self.n = len(config.robots)
        self.pos = start_positions(config.scenario, seed, self.n)
        self.yaw = np.random.default_rng([seed, 0x0D0]).uniform(-np.pi, np.pi, self.n)
        self.twist = np.zeros((self.n, 3))
        self.twist_at = np.full(self.n, -np.inf)
        self.holonomic = np.array([r.drive == "holonomic" for r in config.robots])
        self.dt, self.cmd_timeout = dt, cmd_timeout
        self._conf = conf
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._held: list[Any] = []
        self._pubs: list[zenoh.Publisher] = []
        self._thread = threading.Thread(target=self._loop, daemon=True)

    def __enter__(self) -> SimRobots:
        self._session = open_retrying(self._conf, self.connect_wait)
        s, d = self._session, self.config.domain
        zid = str(s.info.zid())
        node = Node(d, zid, 0, "ros2_sim")
        self._held.append(s.liveliness().declare_token(node.token()))
        self._gids = []
        for r in self.config.robots:
            pose_type = cdr.POSE_TYPES[r.pose_type]
            self._pubs.append(s.declare_publisher(topic_key(d, r.pose_topic, pose_type)))
            self._gids.append(gid_of(zid, 2 * r.id + 1))
            self._held += [
                s.liveliness().declare_token(node.endpoint_token(2 * r.id + 1, "MP",
                                                                 r.pose_topic, pose_type)),
                s.liveliness().declare_token(node.endpoint_token(2 * r.id + 2, "MS",
                                                                 r.cmd_topic, cdr.TWIST)),
                s.declare_subscriber(topic_key(d, r.cmd_topic, cdr.TWIST), self._on_twist(r.id)),
            ]
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(5)
        self._held.clear()
        self._session.close()

    def stop(self) -> None:
        self._stop.set()

    def _on_twist(self, i: int) -> Any:
        def take(sample: zenoh.Sample) -> None:
            vx, vy, wz = cdr.decode_twist(sample.payload.to_bytes())
            with self._lock:
                self.twist[i] = (vx, vy, wz)
                self.twist_at[i] = time.monotonic()
        return take

    def _loop(self) -> None:
        t0 = time.monotonic()
        k = 0
        while not self._stop.is_set():
            self._publish(t0 + k * self.dt)
            k += 1
            wait = t0 + k * self.dt - time.monotonic()
            if wait > 0 and self._stop.wait(wait):
                break
            with self._lock:
                live = (time.monotonic() - self.twist_at) <= self.cmd_timeout
                tw = np.where(live[:, None], self.twist, 0.0)
                tw[~self.holonomic, 1] = 0.0  # a unicycle cannot slide sideways
                c, s = np.cos(self.yaw), np.sin(self.yaw)
                self.applied = tw
                self.pos = self.pos + self.dt * np.stack(
                    [c * tw[:, 0] - s * tw[:, 1], s * tw[:, 0] + c * tw[:, 1]], axis=1)
                self.yaw = np.where(self.holonomic, self.yaw, self.yaw + self.dt * tw[:, 2])

    def _publish(self, stamp: float) -> None:
        with self._lock:
            pos, yaw = self.pos.copy(), self.yaw.copy()
            tw = getattr(self, "applied", np.zeros((self.n, 3)))
        for r, pub in zip(self.config.robots, self._pubs, strict=True):
            i = r.id
            if r.pose_type == "Odometry":
                data = cdr.encode_odometry(pos[i, 0], pos[i, 1], yaw[i], stamp,
                                           (tw[i, 0], tw[i, 1]), tw[i, 2])
            else:
                data = cdr.encode_pose_stamped(pos[i, 0], pos[i, 1], yaw[i], stamp)
            att = encode_attachment(int(stamp / self.dt), time.time_ns(), self._gids[i])
            pub.put(data, attachment=att)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tests.ros2_sim")
    parser.add_argument("config", type=Path)
    parser.add_argument("--connect", required=True)
    parser.add_argument("--seed", type=int, default=None)
    parser.add_argument("--dt", type=float, default=0.01)
    args = parser.parse_args(argv)
    config = load(args.config)
    seed = int(config.scenario.scenario.seed) if args.seed is None else args.seed
    conf = session_config("client", connect=[args.connect])
    with SimRobots(config, conf, seed, dt=args.dt) as sim:
        signal.signal(signal.SIGINT, lambda *_: threading.Thread(target=sim.stop).start())
        signal.signal(signal.SIGTERM, lambda *_: threading.Thread(target=sim.stop).start())
        print(f"READY ros2_sim n={sim.n}", flush=True)
        while not sim._stop.wait(0.5):
            pass
    print("FINAL ros2_sim", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
