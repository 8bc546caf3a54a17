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
     [ns], 16-byte source GID)``, little-endian, the GID preceded by its LEB128 length (16).
2. Type hashes are computed by ``rosbags`` (RIHS01 over the type description), never typed in.
3. Nothing here knows our own protocol (``protocol/``) or the robots.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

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


def gid_of(zid: str, eid: int) -> bytes:
    """A 16-byte GID unique per (session, entity): the zid's bytes, then the entity id."""
    raw = bytes.fromhex(zid.rjust(32, "0"))[-12:]
    return raw + struct.pack("<I", eid & 0xFFFFFFFF)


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
