"""Foxglove ``SceneUpdate`` of one WorldState: what a recording shows in Foxglove's 3D panel.

Rules:
1. It owns the picture of a world instant: robots as arrows along their velocity, disc obstacles
   as flat cylinders, the target as a sphere, and each robot's selected neighbours as lines. It
   must not know who writes the bytes (``deploy.recording.mcap_io`` and ``deploy.view.live`` do).
2. Messages are the foxglove-sdk's protobuf schemas (``foxglove.messages``): the channel's
   schema is ``foxglove.SceneUpdate`` with encoding ``protobuf`` and the FileDescriptorSet the
   SDK ships, so any MCAP reader can decode it without the SDK.
3. The neighbour lines are the law's own selection on ground-truth positions
   (``world.selection.selected_pairs`` with the scenario's ``Params`` and target): flocking's
   half disc SA_d included (a lone robot ahead is linked alone: its s1 is virtual). Sensor
   noise and dropout are not modelled: the lines show the selection on the true positions.
   A swarm so dense that its SR sets would hold more than ``MAX_CANDIDATES`` robot pairs in
   all (estimated from a sample of 64 robots) gets no lines in that update: arrows only.
4. Everything is drawn in the world frame ``FRAME_ID`` (x east, y north, z up), z = 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from foxglove import messages as fm
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from agents.controller import Params
from protocol.messages import WorldState
from world.scenario import Scenario
from world.selection import selected_pairs

FRAME_ID = "world"
SCENE_TOPIC = "/scene"
SCHEMA_NAME = "foxglove.SceneUpdate"
SCHEMA_ENCODING = "protobuf"
#: Robots drawn per update at most; a larger WorldState gets no scene (documented cap).
MAX_SCENE_ROBOTS = 5000
#: Above this many (robot, sensed robot) pairs a scene has no neighbour lines (rule 3).
MAX_CANDIDATES = 2_000_000

_ALIVE = fm.Color(r=0.12, g=0.47, b=0.71, a=1.0)
_DEAD = fm.Color(r=0.55, g=0.55, b=0.55, a=0.8)
_OBSTACLE = fm.Color(r=0.35, g=0.35, b=0.35, a=0.9)
_TARGET = fm.Color(r=0.84, g=0.15, b=0.16, a=1.0)
_EDGE = fm.Color(r=0.17, g=0.63, b=0.17, a=0.8)


class SceneGate:
    """The scene rate limit, in slots of log time.

    A state gets a scene when it falls in a later slot than the last scene's. The slot is
    ``1/rate_hz`` long (0.1 s), and longer for big swarms: at most ``robot_rate`` robots drawn
    per second of log time (default 2000: 200 robots at 10 Hz, 1000 at 2 Hz, 5000 at 0.4 Hz),
    so the scene costs a recording about 0.1 s per second of log time at most. Slots rather
    than a minimum gap, so states arriving at about the rate, with jitter, mostly get a scene.

    Args:
        rate_hz: Scenes per second of log time at most; 0 or less means no limit.
        robot_rate: Robots drawn per second of log time at most; 0 or less means no limit.
    """

    def __init__(self, rate_hz: float = 10.0, robot_rate: float = 2000.0) -> None:
        self._period = 1.0 / rate_hz if rate_hz > 0 else 0.0
        self._robot_rate = robot_rate
        self._last: int | None = None

    def period_ns(self, robots: int) -> int:
        """Slot length for a state of ``robots`` robots, ns (0: no limit)."""
        by_robots = robots / self._robot_rate if self._robot_rate > 0 else 0.0
        return int(1e9 * max(self._period, by_robots))

    def due(self, log_time_ns: int, robots: int = 0) -> bool:
        """Whether a state at ``log_time_ns`` gets a scene (and takes its slot if so)."""
        period = self.period_ns(robots)
        now = int(log_time_ns)
        if period and self._last is not None and now // period <= self._last // period:
            return False
        self._last = now
        return True


def schema_data() -> bytes:
    """The FileDescriptorSet of ``foxglove.SceneUpdate`` (protobuf), as the SDK ships it."""
    return bytes(fm.SceneUpdate.get_schema().data)


@dataclass(frozen=True)
class SceneStyle:
    """Sizes of the drawn primitives, in world units.

    Attributes:
        arrow_length: Length of a robot's arrow (shaft + head).
        line_width: Width of the neighbour lines.
    """

    arrow_length: float = 1.0
    line_width: float = 0.08

    @staticmethod
    def for_scenario(scenario: Scenario) -> SceneStyle:
        """Arrows a third of d_u long, lines a fiftieth: readable at the formation's scale."""
        d_u = float(scenario.swarm.d_u)
        return SceneStyle(arrow_length=d_u / 3.0, line_width=d_u / 50.0)


def neighbour_edges(pos: NDArray[np.float64], scenario: Scenario,
                    params: Params | None = None) -> NDArray[np.intp]:
    """The law's neighbour links on ground truth, as undirected robot-index pairs.

    Args:
        pos: Shape ``(n, 2)``, world frame, units (finite).
        scenario: Gives SR, the target and the control parameters.
        params: Control parameters; defaults to ``scenario.params()``.

    Returns:
        Shape ``(e, 2)``, sorted unique pairs ``(a, b)`` with a < b: each robot with robot s1 and
        s2, and s1 with s2 (the triangle); a flocking robot with a virtual s1 gets only (i, s2).
        Empty for a swarm above ``MAX_CANDIDATES`` (rule 3).
    """
    pos = np.asarray(pos, dtype=np.float64).reshape(-1, 2)
    n = len(pos)
    if n < 2:
        return np.zeros((0, 2), dtype=np.intp)
    sr = float(scenario.swarm.sr)
    sample = np.unique(np.linspace(0, n - 1, 64).astype(np.intp))
    sensed = cKDTree(pos).query_ball_point(pos[sample], sr, return_length=True)
    if sensed.mean() * n > MAX_CANDIDATES:
        return np.zeros((0, 2), dtype=np.intp)
    s1, s2 = selected_pairs(pos, sr, params or scenario.params(), scenario.geometry().target)
    me = np.arange(n)
    pairs = [np.stack([me, s1], 1)[s1 >= 0], np.stack([me, s2], 1)[s2 >= 0],
             np.stack([s1, s2], 1)[(s1 >= 0) & (s2 >= 0)]]
    edges = np.sort(np.concatenate(pairs), axis=1)
    return np.unique(edges, axis=0).astype(np.intp).reshape(-1, 2)


def _timestamp(log_time_ns: int) -> fm.Timestamp:
    return fm.Timestamp(sec=int(log_time_ns // 1_000_000_000),
                        nsec=int(log_time_ns % 1_000_000_000))


def _point(x: float, y: float, z: float = 0.0) -> fm.Vector3:
    return fm.Vector3(x=float(x), y=float(y), z=float(z))


def static_entities(scenario: Scenario, stamp: fm.Timestamp) -> list[fm.SceneEntity]:
    """Obstacles (flat cylinders, height d_u/4) and the target (a sphere), world frame."""
    d_u = float(scenario.swarm.d_u)
    geo = scenario.geometry()
    ident = fm.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
    cylinders = [
        fm.CylinderPrimitive(
            pose=fm.Pose(position=_point(cx, cy, d_u / 8.0), orientation=ident),
            size=fm.Vector3(x=2 * r, y=2 * r, z=d_u / 4.0),
            bottom_scale=1.0, top_scale=1.0, color=_OBSTACLE)
        for cx, cy, r in geo.obstacles]
    out = [fm.SceneEntity(timestamp=stamp, frame_id=FRAME_ID, id="obstacles",
                          cylinders=cylinders)]
    if geo.target is not None and geo.reach_radius is not None:
        r = max(geo.reach_radius / 5.0, d_u / 4.0)
        sphere = fm.SpherePrimitive(pose=fm.Pose(position=_point(*geo.target),
                                                 orientation=ident),
                                    size=fm.Vector3(x=r, y=r, z=r), color=_TARGET)
        out.append(fm.SceneEntity(timestamp=stamp, frame_id=FRAME_ID, id="target",
                                  spheres=[sphere]))
    return out


def scene_update(state: WorldState, scenario: Scenario, log_time_ns: int,
                 style: SceneStyle | None = None) -> fm.SceneUpdate:
    """The SceneUpdate of one instant.

    Args:
        state: The world state (world frame positions and velocities).
        scenario: For SR, d_u, obstacles, target and control parameters.
        log_time_ns: Timestamp of the entities, nanoseconds.
        style: Sizes; defaults to ``SceneStyle.for_scenario``.

    Returns:
        Entities ``robots`` (arrows), ``neighbours`` (one line list), ``obstacles`` and
        ``target``. Robots with non-finite positions are left out.
    """
    st = style or SceneStyle.for_scenario(scenario)
    stamp = _timestamp(log_time_ns)
    pos = np.asarray(state.pos, dtype=np.float64).reshape(-1, 2)
    vel = np.asarray(state.vel, dtype=np.float64).reshape(-1, 2)
    ok = np.isfinite(pos).all(axis=1) & np.isfinite(vel).all(axis=1)
    pos, vel, alive = pos[ok], vel[ok], np.asarray(state.alive, bool)[ok]
    yaw = np.arctan2(vel[:, 1], vel[:, 0])  # 0 (east) for a robot at rest
    qz, qw = np.sin(yaw / 2.0), np.cos(yaw / 2.0)
    length = st.arrow_length
    # The arrow starts at its pose: shift it back by half its length so it is centred on the
    # robot.
    start = pos - 0.5 * length * np.stack([np.cos(yaw), np.sin(yaw)], axis=1)
    arrows = [
        fm.ArrowPrimitive(
            pose=fm.Pose(position=_point(start[i, 0], start[i, 1]),
                         orientation=fm.Quaternion(x=0.0, y=0.0, z=float(qz[i]), w=float(qw[i]))),
            shaft_length=0.6 * length, shaft_diameter=0.15 * length,
            head_length=0.4 * length, head_diameter=0.35 * length,
            color=_ALIVE if alive[i] else _DEAD)
        for i in range(len(pos))]
    edges = neighbour_edges(pos, scenario)
    lines = []
    if len(edges):
        lines.append(fm.LinePrimitive(
            type=fm.LinePrimitiveLineType.LineList, thickness=st.line_width,
            points=[fm.Point3(x=float(x), y=float(y), z=0.0) for x, y in pos],
            indices=[int(i) for i in edges.reshape(-1)], color=_EDGE))
    entities = [
        fm.SceneEntity(timestamp=stamp, frame_id=FRAME_ID, id="robots", arrows=arrows),
        fm.SceneEntity(timestamp=stamp, frame_id=FRAME_ID, id="neighbours", lines=lines),
        *static_entities(scenario, stamp),
    ]
    return fm.SceneUpdate(entities=entities)


def encode_scene(state: WorldState, scenario: Scenario, log_time_ns: int,
                 style: SceneStyle | None = None) -> bytes | None:
    """Protobuf bytes of ``scene_update``, or None above ``MAX_SCENE_ROBOTS`` robots."""
    if len(state.ids) > MAX_SCENE_ROBOTS:
        return None
    return bytes(scene_update(state, scenario, log_time_ns, style).encode())
