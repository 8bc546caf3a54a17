"""Reading the robots' side of the ROS graph: does each ``cmd_vel`` subscriber take what we send?

Rules:
1. Pure: graph tokens (strings, as rmw_zenoh declares them under ``@ros2_lv/<domain>/``) in,
   at most one warning line per robot out. The bridge feeds it from a liveliness subscriber.
2. A robot is warned about once, the first time a subscription (``MS``) on its ``cmd_topic``
   advertises a type name or type hash other than the ones the bridge publishes; later tokens
   for that robot are ignored, matching or not.
3. Tokens of other domains, other topics, publishers, services and nodes are ignored; a token
   that is not rmw_zenoh's form raises ``ProtocolError`` (the caller counts it).
"""

from __future__ import annotations

import threading
from collections.abc import Iterable
from dataclasses import dataclass

from world.ros2.cdr import CMD_TYPES
from world.ros2.keys import parse_endpoint, type_hash


@dataclass(frozen=True)
class Sent:
    """What the bridge publishes on one robot's command topic.

    Attributes:
        robot: Robot id.
        topic: Absolute command topic (``/tb1/cmd_vel``).
        ros_type: ``pkg/msg/Name`` of the command.
    """

    robot: int
    topic: str
    ros_type: str


def _short(h: str) -> str:
    return h if len(h) <= 15 else f"{h[:15]}..."


class CmdTypeWatch:
    """Warns once per robot whose ``cmd_vel`` subscriber advertises another type (rule 2).

    Args:
        domain: ROS domain id of the robots.
        sent: What the bridge publishes, one entry per robot.
    """

    def __init__(self, domain: int, sent: Iterable[Sent]) -> None:
        self.domain = domain
        self._by_topic = {s.topic: s for s in sent}
        self._warned: set[int] = set()
        self._lock = threading.Lock()

    def feed(self, token: str) -> str | None:
        """Takes one graph token; returns a one-line warning, or None.

        Raises:
            ProtocolError: bad-token (rule 3).
        """
        ep = parse_endpoint(token)
        if ep is None or ep.kind != "MS" or ep.domain != self.domain:
            return None
        sent = self._by_topic.get(ep.topic)
        if sent is None:
            return None
        want_hash = type_hash(sent.ros_type)
        if ep.ros_type == sent.ros_type and ep.type_hash == want_hash:
            return None
        with self._lock:
            if sent.robot in self._warned:
                return None
            self._warned.add(sent.robot)
        names = {v: k for k, v in CMD_TYPES.items()}
        if ep.ros_type != sent.ros_type and ep.ros_type in names:
            hint = f'set cmd_type = "{names[ep.ros_type]}" for this robot'
        elif ep.ros_type != sent.ros_type:
            hint = "the bridge can send only " + " or ".join(CMD_TYPES)
        else:
            hint = "same type, other type hash: another ROS 2 distribution?"
        return (f"bridge: WARNING robot {sent.robot}: {ep.node} subscribes to {ep.topic} as "
                f"{ep.ros_type} ({_short(ep.type_hash)}) but the bridge sends {sent.ros_type} "
                f"({_short(want_hash)}); the robot will not move: {hint}")

    @property
    def warned(self) -> frozenset[int]:
        """Ids of the robots warned about so far."""
        with self._lock:
            return frozenset(self._warned)
