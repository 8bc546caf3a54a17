"""The ROS 2 bridge: our world protocol to the agents, rmw_zenoh topics to real robots.

Rules:
1. To the agents it is the world service: ``BridgeService`` is a ``world.service.WorldService``
   whose core (``BridgeCore``) takes positions from the robots' pose topics instead of
   integrating them. Sensing, commands, info, state, stats and liveliness are the service's own
   code (``world.core``, ``world.sensing``), unchanged.
2. ``WorldState.pos`` is the latest measured position; ``WorldState.vel`` the measured velocity
   (Odometry's twist rotated to the compass frame, or the pose's finite difference): what the
   robot does, not what it was told.
3. Each tick the applied compass velocity (speed limit, command watchdog, gone agent, and a pose
   older than ``stale_after`` all give zero) becomes a body-frame twist (``world.ros2.drive``)
   put on the robot's ``cmd_vel`` as its ``cmd_type`` (Twist, or TwistStamped stamped with the
   same wall-clock ns as the attachment, in ``cmd_frame``), with rmw_zenoh's attachment
   (express: not batched). Leaving the service puts a zero twist to every robot, three times
   50 ms apart, before the session closes.
4. ROS names, tokens, GIDs and attachments come from ``world.ros2.keys``; CDR from
   ``world.ros2.cdr``. The bridge declares a node token and one MP/MS token per topic so ROS
   tools see it; each publisher's GID is the hash of its own MP token, as rmw_zenoh's.
5. The bridge is ready only once every robot has sent a pose (``pose_wait`` seconds at most);
   before that no tick runs, so no state ever shows a made-up position.
6. The bridge watches the domain's graph tokens (``world.ros2.graph``) and logs one warning
   line per robot whose ``cmd_vel`` subscriber advertises another type than it sends.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import Any, TextIO

import numpy as np
import zenoh
from numpy.typing import NDArray

from protocol.errors import LaunchError, ProtocolError
from world import physics
from world.core import GONE, WorldCore
from world.ros2 import cdr, drive
from world.ros2.config import BridgeConfig
from world.ros2.graph import CmdTypeWatch, Sent
from world.ros2.keys import (
    ADMIN,
    Node,
    encode_attachment,
    gid_of,
    topic_key,
    topic_key_any_hash,
)
from world.service import WorldService


class BridgeCore(WorldCore):
    """A ``WorldCore`` whose bodies are real robots: poses in, body twists out.

    Args:
        config: The bridge config (its scenario gives SR, tick, limits, obstacles, target).
    """

    def __init__(self, config: BridgeConfig) -> None:
        super().__init__(config.scenario, config.swarm, int(config.scenario.scenario.seed))
        self.config = config
        n = self.n
        self.pos = np.full((n, 2), np.nan)
        self.yaw = np.zeros(n)
        self.meas_vel = np.zeros((n, 2))
        self.pose_at = np.full(n, -math.inf)
        self._stamp = np.full(n, math.nan)
        self.holonomic = np.array([r.drive == "holonomic" for r in config.robots])
        self.poses_seen = threading.Event()
        #: Called after each tick with the ``(n, 3)`` body twists (the shell puts them).
        self.on_twists: Callable[[NDArray[np.float64]], None] | None = None

    def handle_pose(self, i: int, payload: bytes, now: float) -> cdr.Pose2D:
        """Takes robot ``i``'s pose message (CDR of its configured type) received at ``now``.

        Raises:
            ProtocolError: bad-cdr.
        """
        pose = cdr.decode_pose(payload, cdr.POSE_TYPES[self.config.robots[i].pose_type])
        with self.lock:
            xy = np.array([pose.x, pose.y])
            if pose.vel is not None:
                self.meas_vel[i] = pose.vel
            elif pose.stamp > self._stamp[i]:  # NaN compares False: first pose keeps zero
                self.meas_vel[i] = (xy - self.pos[i]) / (pose.stamp - self._stamp[i])
            self._stamp[i] = pose.stamp
            self.pos[i] = xy
            self.yaw[i] = pose.yaw
            self.pose_at[i] = now
            if np.isfinite(self.pose_at).all():
                self.poses_seen.set()
        return pose

    def step(self, now: float) -> None:
        """One tick: sample the poses into the state and the index, decide the body twists."""
        with self.lock:
            fresh = (now - self.pose_at) <= self.config.stale_after
            self.applied = physics.applied_velocity(self.cmd_vel, now - self.cmd_at,
                                                    (self.status != GONE) & fresh, self.v_max,
                                                    self.watchdog)
            self.vel = np.where(fresh[:, None], self.meas_vel, 0.0)
            self.tick += 1
            self._index = self._make_index()
            twists = self.body_twists(self.applied, self.yaw)
        if self.on_twists is not None:
            self.on_twists(twists)

    def body_twists(self, vel: NDArray[np.float64], yaw: NDArray[np.float64]
                    ) -> NDArray[np.float64]:
        """Shape ``(n, 3)`` body twists ``(vx, vy, wz)`` for compass velocities ``vel``."""
        uni = drive.unicycle(vel, yaw, self.config.drive)
        hol = drive.holonomic(vel, yaw)
        return np.where(self.holonomic[:, None], hol, uni)


class BridgeService(WorldService):
    """``tfa bridge ros2``: the world service over a ``BridgeCore`` plus the ROS 2 side.

    Args:
        config: The validated bridge config.
        conf: The Zenoh session config, built by the command from ``config.zenoh``.
        status_every: Seconds between status lines; 0 disables them.
        log: Where log lines go.
    """

    core: BridgeCore  # the world service's core, with the ROS side's pose handling

    def __init__(self, config: BridgeConfig, conf: zenoh.Config, status_every: float = 5.0,
                 log: TextIO | None = None) -> None:
        super().__init__(config.scenario, config.swarm, int(config.scenario.scenario.seed),
                         conf, status_every=status_every, log=log)
        self.config = config
        self.core = BridgeCore(config)
        self.keys = self.core.keys
        self._cmd_pubs: list[zenoh.Publisher] = []
        self._gids: list[bytes] = []
        self._seq = [0] * self.core.n
        self._ros_lock = threading.Lock()
        self.core.on_twists = self.put_twists
        self.watch = CmdTypeWatch(config.domain, (Sent(r.id, r.cmd_topic, r.cmd_ros_type)
                                                  for r in config.robots))

    def _prepare(self, s: zenoh.Session) -> None:
        """Declares the ROS side, then waits for every robot's first pose (the world's
        protocol is declared only once every body has a position)."""
        self._declare_ros(s)
        if not self.core.poses_seen.wait(self.config.pose_wait):
            missing = [r.pose_topic for r in self.config.robots
                       if not math.isfinite(self.core.pose_at[r.id])]
            raise LaunchError(f"no pose within {self.config.pose_wait}s on: "
                              f"{', '.join(missing)}")

    def _before_close(self) -> None:
        self.send_zero()  # physics has stopped: nothing can overwrite the last zero Twist

    # ---------------------------------------------------------------------------- ROS side
    def _declare_ros(self, s: zenoh.Session) -> None:
        zid = str(s.info.zid())
        node = Node(self.config.domain, zid, 0, self.config.node)
        held: list[Any] = [s.liveliness().declare_token(node.token())]
        eid = 1
        for r in self.config.robots:
            pose_type = cdr.POSE_TYPES[r.pose_type]
            self._cmd_pubs.append(s.declare_publisher(  # express: no batching delay
                topic_key(self.config.domain, r.cmd_topic, r.cmd_ros_type), express=True))
            token = node.endpoint_token(eid, "MP", r.cmd_topic, r.cmd_ros_type)
            self._gids.append(gid_of(token))
            held.append(s.liveliness().declare_token(token))
            held.append(s.declare_subscriber(
                topic_key_any_hash(self.config.domain, r.pose_topic, pose_type),
                self._guard("pose", self._on_pose(r.id))))
            held.append(s.liveliness().declare_token(
                node.endpoint_token(eid + 1, "MS", r.pose_topic, pose_type)))
            eid += 2
        held.append(s.liveliness().declare_subscriber(
            f"{ADMIN}/{self.config.domain}/**", self._guard("graph", self._on_graph),
            history=True))
        self._held += held

    def _on_graph(self, sample: zenoh.Sample) -> None:
        if sample.kind != zenoh.SampleKind.PUT:
            return
        try:
            warning = self.watch.feed(str(sample.key_expr))
        except ProtocolError as exc:
            self.counters.reject("graph", exc, str(sample.key_expr))
            return
        if warning is not None:
            self.counters.count("cmd_type_mismatch")
            print(warning, file=self.log, flush=True)

    def _on_pose(self, i: int) -> Any:
        def take(sample: zenoh.Sample) -> None:
            if sample.kind != zenoh.SampleKind.PUT:
                return
            try:
                self.core.handle_pose(i, sample.payload.to_bytes(), time.monotonic())
            except ProtocolError as exc:
                self.counters.reject("pose", exc, str(sample.key_expr))
                return
            self.counters.count("poses")
        return take

    def put_twists(self, twists: NDArray[np.float64]) -> None:
        """Puts one command per robot on its cmd_vel, with rmw_zenoh's attachment.

        Args:
            twists: Shape ``(n, 3)`` body twists ``(vx, vy, wz)``, units/s and rad/s.
        """
        with self._ros_lock:
            for i, pub in enumerate(self._cmd_pubs):
                r = self.config.robots[i]
                self._seq[i] += 1
                now_ns = time.time_ns()
                att = encode_attachment(self._seq[i], now_ns, self._gids[i])
                tw = (float(twists[i, 0]), float(twists[i, 1]), float(twists[i, 2]))
                pub.put(cdr.encode_cmd(r.cmd_ros_type, tw, now_ns, r.cmd_frame), attachment=att)
        self.counters.count("twists", len(self._cmd_pubs))

    def send_zero(self, rounds: int = 3, gap: float = 0.05) -> None:
        """A zero twist to every robot, ``rounds`` times ``gap`` s apart (on exit): the last
        word a robot hears must be stop, even if one put is lost as the session closes."""
        for k in range(rounds):
            self.put_twists(np.zeros((self.core.n, 3)))
            if k + 1 < rounds:
                time.sleep(gap)
