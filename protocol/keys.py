"""Every Zenoh key expression of the protocol, in one table.

Rules:
1. All keys live under ``tfa/<swarm>/``; ``<swarm>`` is a single chunk of ``[A-Za-z0-9_-]``.
2. Robot ids are non-negative integers written in decimal without leading zeros.
3. Nothing outside this module spells a key by hand.

| key                               | kind              | who declares      | payload            |
|-----------------------------------|-------------------|-------------------|--------------------|
| ``tfa/<swarm>/sense/<id>``        | queryable         | world (or bridge) | SenseRequest→Reply |
| ``tfa/<swarm>/cmd/<id>``          | put               | agent ``<id>``    | Command            |
| ``tfa/<swarm>/alive/<id>``        | liveliness token  | agent ``<id>``    | (none)             |
| ``tfa/<swarm>/world/alive``       | liveliness token  | world (or bridge) | (none)             |
| ``tfa/<swarm>/world/state``       | put (stream)      | world (or bridge) | WorldState         |
| ``tfa/<swarm>/world/info``        | queryable         | world (or bridge) | WorldInfo          |
| ``tfa/<swarm>/world/served/<id>`` | put (record only) | world (or bridge) | SenseExchange      |
| ``tfa/<swarm>/world/stats``       | queryable         | world (or bridge) | world_stats map    |
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from protocol.errors import ProtocolError
from protocol.validate import shown

_SWARM_RE = re.compile(r"^[A-Za-z0-9_-]{1,64}$")
_ID_RE = re.compile(r"^(0|[1-9][0-9]{0,8})$")
MAX_ROBOT_ID = 999_999_999


def check_swarm(name: str) -> str:
    """Returns ``name`` if it is a valid swarm name, else raises ProtocolError."""
    if type(name) is not str or not _SWARM_RE.match(name):
        raise ProtocolError("bad-swarm",
                            f"swarm name {shown(name)} must match [A-Za-z0-9_-]{{1,64}}")
    return name


def check_robot_id(robot_id: object) -> int:
    """Returns ``robot_id`` if it is exactly an ``int`` in [0, MAX_ROBOT_ID], else raises
    ProtocolError (``bool`` and int subclasses are not robot ids)."""
    if type(robot_id) is not int:
        raise ProtocolError("bad-id", f"robot id must be an integer, got {type(robot_id).__name__}")
    if not 0 <= robot_id <= MAX_ROBOT_ID:
        raise ProtocolError("bad-id", f"robot id {shown(robot_id)} outside [0, {MAX_ROBOT_ID}]")
    return robot_id


@dataclass(frozen=True)
class Keys:
    """The key expressions of one swarm.

    Args:
        swarm: The swarm name, the second chunk of every key.
    """

    swarm: str = "default"

    def __post_init__(self) -> None:
        check_swarm(self.swarm)

    @property
    def prefix(self) -> str:
        return f"tfa/{self.swarm}"

    def head(self, kind: str) -> str:
        """What a robot's key of ``kind`` (sense, cmd, alive, served) holds before its id."""
        return f"{self.prefix}/world/served/" if kind == "served" else f"{self.prefix}/{kind}/"

    def sense(self, robot_id: int) -> str:
        return f"{self.head('sense')}{check_robot_id(robot_id)}"

    def cmd(self, robot_id: int) -> str:
        return f"{self.head('cmd')}{check_robot_id(robot_id)}"

    def alive(self, robot_id: int) -> str:
        return f"{self.head('alive')}{check_robot_id(robot_id)}"

    def served(self, robot_id: int) -> str:
        return f"{self.head('served')}{check_robot_id(robot_id)}"

    @property
    def sense_all(self) -> str:
        return f"{self.prefix}/sense/*"

    @property
    def cmd_all(self) -> str:
        return f"{self.prefix}/cmd/*"

    @property
    def alive_all(self) -> str:
        return f"{self.prefix}/alive/*"

    @property
    def served_all(self) -> str:
        """``world/served/*``: the world's one publisher for its matching status (recorders)."""
        return f"{self.prefix}/world/served/*"

    @property
    def world_alive(self) -> str:
        return f"{self.prefix}/world/alive"

    @property
    def state(self) -> str:
        return f"{self.prefix}/world/state"

    @property
    def info(self) -> str:
        return f"{self.prefix}/world/info"

    @property
    def stats(self) -> str:
        return f"{self.prefix}/world/stats"

    @property
    def everything(self) -> str:
        return f"{self.prefix}/**"

    def robot_id_of(self, key: str, kind: str) -> int:
        """Parses the robot id out of ``tfa/<swarm>/<kind>/<id>`` (kind: sense, cmd, alive, served).

        Raises:
            ProtocolError: ``bad-key`` if ``key`` is not of that form.
        """
        head = self.head(kind)
        tail = str(key)[len(head):] if str(key).startswith(head) else None
        if tail is None or not _ID_RE.match(tail):
            raise ProtocolError("bad-key", f"{key!r} is not a {kind} key of swarm {self.swarm!r}")
        return int(tail)
