"""Simulated kinematic robots behind a ROS 2 bridge: poses out, Twist(Stamped) in, over rmw_zenoh.

Run as ``python -m tests.ros2_sim CONFIG --connect EP [--seed S] [--cmd-type T]``: one process,
one Zenoh client session, every robot of the bridge config. Prints ``READY ros2_sim n=<n>`` once
declared. ``--cmd-type`` makes every robot subscribe to that type instead of its configured one
(a robot set up differently from the bridge).

Rules:
1. Kinematics only: a unicycle integrates ``x += v cos(th) dt, y += v sin(th) dt, th += w dt``
   from its body Twist; a holonomic robot moves by its body (vx, vy) rotated by its heading.
2. A robot whose last Twist is older than ``cmd_timeout`` stops (as TurtleBot firmware does).
3. Start positions are the scenario's (``world.core.start_positions``), headings seeded.
4. Poses go out on each robot's ``pose_topic`` as its ``pose_type`` (Odometry or PoseStamped),
   with rmw_zenoh's attachment; the sim also declares its node and MP/MS tokens.
5. The sim's wire code is its own (``tests.ros2_wire_sim``): keys, tokens, GIDs, attachments
   and CDR written from rmw_zenoh's design and ROS's ``.msg`` files, without the bridge's
   ``world.ros2.keys`` or ``world.ros2.cdr`` (so the two sides cannot share a mistake there).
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
from tests import ros2_wire_sim as wire
from world.core import start_positions
from world.ros2.config import BridgeConfig, load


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
                 cmd_timeout: float = 0.5, connect_wait: float = 30.0,
                 cmd_type: str | None = None) -> None:
        self.connect_wait = connect_wait
        #: Per robot, the ROS type its cmd_vel subscription takes.
        self.cmd_types = [wire.CMD_TYPES[cmd_type or r.cmd_type] for r in config.robots]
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
        self._held.append(s.liveliness().declare_token(wire.node_token(d, zid, "ros2_sim")))
        self._gids = []
        for r in self.config.robots:
            pose_type = wire.POSE_TYPES[r.pose_type]
            cmd_type = self.cmd_types[r.id]
            mp = wire.endpoint_token(d, zid, 2 * r.id + 1, "MP", "ros2_sim", r.pose_topic,
                                     pose_type)
            ms = wire.endpoint_token(d, zid, 2 * r.id + 2, "MS", "ros2_sim", r.cmd_topic,
                                     cmd_type)
            self._pubs.append(s.declare_publisher(wire.data_key(d, r.pose_topic, pose_type)))
            self._gids.append(wire.gid(mp))
            self._held += [
                s.liveliness().declare_token(mp),
                s.liveliness().declare_token(ms),
                s.declare_subscriber(wire.data_key(d, r.cmd_topic, cmd_type),
                                     self._on_twist(r.id, cmd_type)),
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

    def _on_twist(self, i: int, cmd_type: str) -> Any:
        def take(sample: zenoh.Sample) -> None:
            vx, vy, wz = wire.decode_cmd(sample.payload.to_bytes(), cmd_type)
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
            stamp_ns = round(stamp * 1e9)
            if r.pose_type == "Odometry":
                data = wire.odometry(float(pos[i, 0]), float(pos[i, 1]), float(yaw[i]), stamp_ns,
                                     (float(tw[i, 0]), float(tw[i, 1])), float(tw[i, 2]))
            else:
                data = wire.pose_stamped(float(pos[i, 0]), float(pos[i, 1]), float(yaw[i]),
                                         stamp_ns)
            att = wire.attachment(int(stamp / self.dt), time.time_ns(), self._gids[i])
            pub.put(data, attachment=att)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tests.ros2_sim")
    parser.add_argument("config", type=Path)
    parser.add_argument("--connect", required=True)
    parser.add_argument("--seed", type=int, default=None)
    parser.add_argument("--dt", type=float, default=0.01)
    parser.add_argument("--cmd-type", choices=sorted(wire.CMD_TYPES), default=None)
    args = parser.parse_args(argv)
    config = load(args.config)
    seed = int(config.scenario.scenario.seed) if args.seed is None else args.seed
    conf = session_config("client", connect=[args.connect])
    with SimRobots(config, conf, seed, dt=args.dt, cmd_type=args.cmd_type) as sim:
        signal.signal(signal.SIGINT, lambda *_: threading.Thread(target=sim.stop).start())
        signal.signal(signal.SIGTERM, lambda *_: threading.Thread(target=sim.stop).start())
        print(f"READY ros2_sim n={sim.n}", flush=True)
        while not sim._stop.wait(0.5):
            pass
    print("FINAL ros2_sim", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
