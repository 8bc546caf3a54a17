"""The bridge's TOML config (``tfa bridge ros2 CONFIG``): strict, every error names its key.

Rules:
1. Sections ``[bridge]``, ``[zenoh]``, ``[drive]``, ``[[robots]]``; unknown keys and values
   are errors, each naming its key in one line.
2. Robot ids are 0..n-1, each once; the scenario (name or path, relative to the config file)
   gives SR, speed limit, tick, watchdog, obstacles and target; its ``scenario.n`` is set to the
   number of robots.
3. ``cmd_type`` (``Twist`` or ``TwistStamped``) and ``cmd_frame`` (the TwistStamped header's
   frame id) are set in ``[bridge]`` for every robot and may be overridden per robot.
4. No session here, and no Zenoh config: the command builds that from ``zenoh`` (``mode``,
   ``connect``, ``listen``) with the profiles of ``deploy/``, which this layer does not import.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from protocol.errors import ConfigError, ProtocolError
from protocol.keys import check_swarm
from world import scenario as scenarios
from world.ros2.cdr import CMD_TYPES, POSE_TYPES
from world.ros2.drive import DriveLimits
from world.ros2.keys import check_topic

DRIVES = ("unicycle", "holonomic")


@dataclass(frozen=True)
class Robot:
    """One robot: where its pose comes from, where its command goes, how it drives.

    Attributes:
        id: Robot id, 0..n-1 (our protocol's id of its agent).
        pose_topic: Absolute ROS topic of its pose.
        cmd_topic: Absolute ROS topic of its velocity command.
        pose_type: A key of ``cdr.POSE_TYPES`` (``PoseStamped`` or ``Odometry``).
        drive: ``unicycle`` or ``holonomic``.
        cmd_type: A key of ``cdr.CMD_TYPES`` (``Twist`` or ``TwistStamped``).
        cmd_frame: Frame id in a TwistStamped's header (unused for Twist).
    """

    id: int
    pose_topic: str
    cmd_topic: str
    pose_type: str = "PoseStamped"
    drive: str = "unicycle"
    cmd_type: str = "Twist"
    cmd_frame: str = "base_link"

    @property
    def cmd_ros_type(self) -> str:
        """The ROS type of the command, e.g. ``geometry_msgs/msg/TwistStamped``."""
        return CMD_TYPES[self.cmd_type]


@dataclass(frozen=True)
class BridgeConfig:
    """A validated bridge config.

    Attributes:
        swarm: Our swarm name (``tfa/<swarm>/...``).
        scenario: The scenario (``scenario.n`` = number of robots).
        domain: ROS domain id (first chunk of every ROS key).
        node: ROS node name of the bridge.
        stale_after: A pose older than this (s, receipt time) stops its robot.
        pose_wait: Seconds to wait for every robot's first pose before giving up.
        zenoh: ``mode``, ``connect``, ``listen`` of the one Zenoh session.
        drive: Limits of the unicycle law.
        robots: By id, 0..n-1.
    """

    swarm: str
    scenario: scenarios.Scenario
    domain: int
    node: str
    stale_after: float
    pose_wait: float
    zenoh: dict[str, Any]
    drive: DriveLimits
    robots: tuple[Robot, ...]


def _table(doc: dict[str, Any], name: str, allowed: set[str]) -> dict[str, Any]:
    tab = doc.get(name, {})
    if not isinstance(tab, dict):
        raise ConfigError(f"[{name}] must be a table")
    unknown = set(tab) - allowed
    if unknown:
        raise ConfigError(f"[{name}]: unknown key(s) {', '.join(sorted(unknown))}; "
                          f"allowed: {', '.join(sorted(allowed))}")
    return tab


def _typed(where: str, value: Any, kind: type | tuple[type, ...]) -> Any:
    if isinstance(value, bool) or not isinstance(value, kind):
        raise ConfigError(f"{where}: expected {getattr(kind, '__name__', kind)}, got {value!r}")
    return value


def _cmd_type(where: str, value: Any) -> str:
    if not isinstance(value, str) or value not in CMD_TYPES:
        raise ConfigError(f"{where}: {value!r} is not one of {', '.join(CMD_TYPES)}")
    return str(value)


def _frame(where: str, value: Any) -> str:
    frame = _typed(where, value, str)
    if not all(c.isprintable() and not c.isspace() for c in frame):
        raise ConfigError(f"{where}: {frame!r} must have no spaces or control characters")
    return str(frame)


def _robot(i: int, raw: Any, cmd_type: str, cmd_frame: str) -> Robot:
    where = f"robots[{i}]"
    if not isinstance(raw, dict):
        raise ConfigError(f"{where} must be a table")
    allowed = {f.name for f in fields(Robot)}
    unknown = set(raw) - allowed
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(sorted(unknown))}; allowed: "
                          f"{', '.join(sorted(allowed))}")
    missing = {"id", "pose_topic", "cmd_topic"} - set(raw)
    if missing:
        raise ConfigError(f"{where}: missing key(s) {', '.join(sorted(missing))}")
    robot = Robot(**{"cmd_type": cmd_type, "cmd_frame": cmd_frame, **raw})
    _typed(f"{where}.id", robot.id, int)
    _cmd_type(f"{where}.cmd_type", robot.cmd_type)
    _frame(f"{where}.cmd_frame", robot.cmd_frame)
    for key in ("pose_topic", "cmd_topic"):
        try:
            check_topic(getattr(robot, key))
        except ProtocolError as exc:
            raise ConfigError(f"{where}.{key}: {exc}") from None
    if not isinstance(robot.pose_type, str) or robot.pose_type not in POSE_TYPES:
        raise ConfigError(f"{where}.pose_type: {robot.pose_type!r} is not one of "
                          f"{', '.join(POSE_TYPES)}")
    if robot.drive not in DRIVES:
        raise ConfigError(f"{where}.drive: {robot.drive!r} is not one of {', '.join(DRIVES)}")
    return robot


def parse(text: str, where: str = "<config>", base: Path | None = None) -> BridgeConfig:
    """Parses and validates a bridge config; raises ConfigError with the offending key."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{where}: not valid TOML: {exc}") from None
    unknown = set(doc) - {"bridge", "zenoh", "drive", "robots"}
    if unknown:
        raise ConfigError(f"{where}: unknown section(s) {', '.join(sorted(unknown))}")
    b = _table(doc, "bridge", {"swarm", "scenario", "domain", "node", "stale_after",
                               "pose_wait", "cmd_type", "cmd_frame"})
    z = _table(doc, "zenoh", {"mode", "connect", "listen"})
    d = _table(doc, "drive", {f.name for f in fields(DriveLimits)})
    raw_robots = doc.get("robots")
    if not isinstance(raw_robots, list) or not raw_robots:
        raise ConfigError(f"{where}: needs at least one [[robots]] table")
    cmd_type = _cmd_type("[bridge].cmd_type", b.get("cmd_type", "Twist"))
    cmd_frame = _frame("[bridge].cmd_frame", b.get("cmd_frame", "base_link"))
    robots = tuple(sorted((_robot(i, r, cmd_type, cmd_frame) for i, r in enumerate(raw_robots)),
                          key=lambda r: r.id))
    if [r.id for r in robots] != list(range(len(robots))):
        raise ConfigError(f"{where}: robot ids must be 0..{len(robots) - 1}, each once; got "
                          f"{[r.id for r in robots]}")
    try:
        swarm = check_swarm(b.get("swarm", "default"))
    except ProtocolError as exc:
        raise ConfigError(f"[bridge].swarm: {exc}") from None
    scen_name = _typed("[bridge].scenario", b.get("scenario", "flock20"), str)
    if scen_name.endswith(".toml") and base is not None and not Path(scen_name).is_absolute():
        scen_name = str(base / scen_name)
    scen = scenarios.load(scen_name, [f"scenario.n={len(robots)}"])
    domain = _typed("[bridge].domain", b.get("domain", 0), int)
    if not 0 <= domain <= 232:
        raise ConfigError(f"[bridge].domain: {domain} outside 0..232")
    limits = {k: float(_typed(f"[drive].{k}", v, (int, float))) for k, v in d.items()}
    drive = DriveLimits(**limits)
    if min(drive.max_linear, drive.max_angular, drive.k_turn, drive.align_angle) <= 0 or \
            drive.align_angle > math.pi / 2:
        raise ConfigError(f"[drive]: limits must be > 0 and align_angle <= pi/2, got {drive}")
    stale = float(_typed("[bridge].stale_after", b.get("stale_after", 0.5), (int, float)))
    wait = float(_typed("[bridge].pose_wait", b.get("pose_wait", 30.0), (int, float)))
    if stale <= 0 or wait <= 0:
        raise ConfigError("[bridge]: stale_after and pose_wait must be > 0")
    mode = z.get("mode", "client")
    if mode not in ("client", "peer", "router"):
        raise ConfigError(f"[zenoh].mode: {mode!r} is not client, peer or router")
    zen = {"mode": mode}
    for key in ("connect", "listen"):
        val = z.get(key, [])
        if not isinstance(val, list) or not all(isinstance(v, str) for v in val):
            raise ConfigError(f"[zenoh].{key}: expected a list of endpoints, got {val!r}")
        zen[key] = list(val)
    node = _typed("[bridge].node", b.get("node", "tfa_bridge"), str)
    if not node or not all(c.isalnum() or c == "_" for c in node):
        raise ConfigError(f"[bridge].node: {node!r} must be letters, digits and _")
    return BridgeConfig(swarm=swarm, scenario=scen, domain=domain, node=node, stale_after=stale,
                        pose_wait=wait, zenoh=zen, drive=drive, robots=robots)


def load(path: Path) -> BridgeConfig:
    """Reads and parses a config file; raises ConfigError if unreadable or invalid."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{path}: {exc.strerror or exc}") from None
    return parse(text, str(path), path.parent)
