"""The wire contract of tfa-swarm: key expressions, msgpack messages and their validation.

Agents, the world service, hardware bridges and the recorder import only this package to talk
to each other. ``protocol/README.md`` is the normative specification; this code implements it.
"""

from protocol.errors import ProtocolError
from protocol.keys import Keys
from protocol.messages import (
    PROTOCOL_VERSION,
    Command,
    LivelinessEvent,
    SenseExchange,
    SenseReply,
    SenseRequest,
    WorldInfo,
    WorldState,
)

__all__ = [
    "PROTOCOL_VERSION",
    "Command",
    "Keys",
    "LivelinessEvent",
    "ProtocolError",
    "SenseExchange",
    "SenseReply",
    "SenseRequest",
    "WorldInfo",
    "WorldState",
]
