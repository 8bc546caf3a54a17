"""rmw_zenoh wire names: topic key expressions, graph liveliness tokens, the sample attachment.

Rules:
1. Pure string/byte functions, no session. Formats follow rmw_zenoh's design notes
   (``docs/design.md`` of ros2/rmw_zenoh):
   - data key ``<domain>/<topic without leading slash>/<dds type>/<type hash>``, with the DDS
     type name ``pkg::msg::dds_::Name_`` and the hash ``RIHS01_<64 hex>``;
   - graph token ``@ros2_lv/<domain>/<zid>/<nid>/<eid>/<MP|MS|NN>/<enclave>/<namespace>/
     <node>[/<topic>/<type>/<hash>/<qos>]``, where every ``/`` inside a name becomes ``%`` and an
     empty name is ``%``;
   - attachment: zenoh-ext serialisation of ``(int64 sequence_number, int64 source_timestamp
     [ns], 16-byte source GID)``, little-endian, the GID preceded by its LEB128 length (16);
   - GID: XXH3-128 (seed 0) of the entity's whole liveliness token string, stored as the
     hash's low 64 bits then its high 64 bits, each little-endian (rmw_zenoh's
     ``liveliness_utils.cpp``, ``Entity::Entity``: ``memcpy(gid, &low64, 8)`` then
     ``&high64`` on a little-endian host), so ``ros2 topic info -v`` and the attachment agree.
2. Type hashes are computed by ``rosbags`` (RIHS01 over the type description), never typed in.
3. Nothing here knows our own protocol (``protocol/``) or the robots.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import xxhash
from rosbags.typesys import Stores, get_typestore

from protocol.errors import ProtocolError

ADMIN = "@ros2_lv"
GID_SIZE = 16
#: QoS chunk of a token: every field at rmw_zenoh's default (reliable, volatile, keep last)
#: except the history depth.
DEFAULT_QOS_DEPTH = 10


@lru_cache(maxsize=1)
def typestore() -> Any:
    """The rosbags type store of ROS 2 Jazzy (message definitions and serialisers)."""
    return get_typestore(Stores.ROS2_JAZZY)


def dds_type(ros_type: str) -> str:
    """``geometry_msgs/msg/Twist`` -> ``geometry_msgs::msg::dds_::Twist_``."""
    pkg, kind, name = _split_type(ros_type)
    return f"{pkg}::{kind}::dds_::{name}_"


def ros_type_of(dds: str) -> str:
    """``geometry_msgs::msg::dds_::Twist_`` -> ``geometry_msgs/msg/Twist``; raises
    ProtocolError if ``dds`` is not of that form."""
    parts = dds.split("::")
    if len(parts) != 4 or parts[2] != "dds_" or not parts[3].endswith("_") or \
            not all(parts[:2]) or len(parts[3]) < 2:
        raise ProtocolError("bad-type", f"DDS type {dds!r} is not pkg::msg::dds_::Name_")
    return f"{parts[0]}/{parts[1]}/{parts[3][:-1]}"


def _split_type(ros_type: str) -> tuple[str, str, str]:
    parts = ros_type.split("/")
    if len(parts) != 3 or not all(parts):
        raise ProtocolError("bad-type", f"ROS type {ros_type!r} is not pkg/msg/Name")
    return parts[0], parts[1], parts[2]


@lru_cache(maxsize=64)
def type_hash(ros_type: str) -> str:
    """The RIHS01 hash of ``ros_type`` as rosbags computes it: ``RIHS01_<64 hex>``."""
    if ros_type not in typestore().types:
        raise ProtocolError("bad-type", f"ROS type {ros_type!r} is not in the type store")
    return str(typestore().hash_rihs01(ros_type))


def check_topic(topic: str) -> str:
    """Returns ``topic`` if it is an absolute ROS name (``/a/b``), else raises ProtocolError."""
    ok = (isinstance(topic, str) and topic.startswith("/") and not topic.endswith("/")
          and "//" not in topic and all(c.isalnum() or c in "_/" for c in topic)
          and len(topic) > 1)
    if not ok:
        raise ProtocolError("bad-topic", f"topic {topic!r} must be absolute, like /robot1/odom")
    return topic


def topic_key(domain: int, topic: str, ros_type: str) -> str:
    """The data key expression of a topic, e.g. ``0/tb1/cmd_vel/geometry_msgs::msg::dds_::
    Twist_/RIHS01_...``."""
    return f"{domain}/{check_topic(topic)[1:]}/{dds_type(ros_type)}/{type_hash(ros_type)}"


def topic_key_any_hash(domain: int, topic: str, ros_type: str) -> str:
    """The same key with ``*`` for the hash: matches publishers of any distro's hash."""
    return f"{domain}/{check_topic(topic)[1:]}/{dds_type(ros_type)}/*"


def mangle(name: str) -> str:
    """A name as one token chunk: ``/`` -> ``%``; empty -> ``%``."""
    return name.replace("/", "%") if name else "%"


def demangle(chunk: str) -> str:
    """A token chunk back to a name: ``%`` -> ``/`` (so ``%`` alone is ``/``)."""
    return chunk.replace("%", "/")


def qos_chunk(depth: int = DEFAULT_QOS_DEPTH) -> str:
    """The QoS chunk with all defaults but the depth: ``::,<depth>:,:,:,,``."""
    return f"::,{depth}:,:,:,,"


@dataclass(frozen=True)
class Node:
    """One ROS node in the graph.

    Args:
        domain: ROS domain id.
        zid: The Zenoh session id (hex string) of the process.
        nid: The node's id within the session.
        name: Node name (no slash).
        namespace: ROS namespace ("" for none).
    """

    domain: int
    zid: str
    nid: int
    name: str
    namespace: str = ""

    def _prefix(self, eid: int, kind: str) -> str:
        return (f"{ADMIN}/{self.domain}/{self.zid}/{self.nid}/{eid}/{kind}/%/"
                f"{mangle(self.namespace)}/{self.name}")

    def token(self) -> str:
        """The node's own token (entity id = node id, kind NN)."""
        return self._prefix(self.nid, "NN")

    def endpoint_token(self, eid: int, kind: str, topic: str, ros_type: str,
                       depth: int = DEFAULT_QOS_DEPTH) -> str:
        """The token of a publisher (``MP``) or subscription (``MS``) of this node."""
        if kind not in ("MP", "MS"):
            raise ProtocolError("bad-kind", f"entity kind {kind!r} is not MP or MS")
        return (f"{self._prefix(eid, kind)}/{mangle(check_topic(topic))}/{dds_type(ros_type)}/"
                f"{type_hash(ros_type)}/{qos_chunk(depth)}")


def gid_of(token: str) -> bytes:
    """The 16-byte GID rmw_zenoh gives the entity whose liveliness token is ``token``.

    Args:
        token: The entity's whole liveliness key expression (``@ros2_lv/...``).

    Returns:
        XXH3-128 (seed 0) of the token's UTF-8 bytes: low 64 bits little-endian, then high 64
        bits little-endian, i.e. the 128-bit value as 16 little-endian bytes.
    """
    return xxhash.xxh3_128_intdigest(token.encode("utf-8")).to_bytes(GID_SIZE, "little")


def encode_attachment(seq: int, stamp_ns: int, gid: bytes) -> bytes:
    """rmw_zenoh's attachment: int64 seq, int64 timestamp (ns), LEB128(16), 16-byte GID."""
    if len(gid) != GID_SIZE:
        raise ProtocolError("bad-gid", f"GID must be {GID_SIZE} bytes, got {len(gid)}")
    return struct.pack("<qqB", seq, stamp_ns, GID_SIZE) + gid


def decode_attachment(data: bytes) -> tuple[int, int, bytes]:
    """Inverse of ``encode_attachment``: ``(seq, stamp_ns, gid)``; raises ProtocolError."""
    if len(data) != 17 + GID_SIZE or data[16] != GID_SIZE:
        raise ProtocolError("bad-attachment", f"attachment of {len(data)} bytes is not "
                                              f"seq/timestamp/gid")
    seq, stamp = struct.unpack_from("<qq", data)
    return seq, stamp, bytes(data[17:])


#: Number of ``/`` chunks in an endpoint (MP, MS, SS, SC) token; a node token has 9.
ENDPOINT_CHUNKS = 13


@dataclass(frozen=True)
class Endpoint:
    """A publisher, subscription, service or client read from a graph token.

    Attributes:
        domain: ROS domain id.
        zid: Zenoh session id of the process that declared it.
        kind: ``MP``, ``MS``, ``SS`` or ``SC``.
        node: Fully qualified node name (``/tb1/turtlebot3_node``).
        topic: Topic name, absolute (``/tb1/cmd_vel``).
        ros_type: ``pkg/msg/Name``.
        type_hash: ``RIHS01_<64 hex>`` (or what the peer put there, e.g. Humble's
            ``TypeHashNotSupported``).
    """

    domain: int
    zid: str
    kind: str
    node: str
    topic: str
    ros_type: str
    type_hash: str


def parse_endpoint(token: str) -> Endpoint | None:
    """Reads an endpoint token (module rule 1); None for a node token.

    Raises:
        ProtocolError: bad-token, if ``token`` is not an rmw_zenoh graph token.
    """
    parts = token.split("/")
    if len(parts) == ENDPOINT_CHUNKS - 4 and parts[0] == ADMIN and parts[5] == "NN":
        return None
    if len(parts) != ENDPOINT_CHUNKS or parts[0] != ADMIN or not parts[1].isdigit() or \
            parts[5] not in ("MP", "MS", "SS", "SC") or not all(parts[:12]):
        raise ProtocolError("bad-token", f"not an rmw_zenoh graph token: {token[:120]!r}")
    ns = demangle(parts[7])
    node = f"{ns.rstrip('/')}/{demangle(parts[8])}"
    try:
        ros_type = ros_type_of(parts[10])
    except ProtocolError as exc:
        raise ProtocolError("bad-token", f"{exc}, in token {token[:120]!r}") from None
    return Endpoint(int(parts[1]), parts[2], parts[5], node, demangle(parts[9]), ros_type,
                    parts[11])
