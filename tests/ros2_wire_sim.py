"""The test robots' own rmw_zenoh wire code: written from the sources, not from the bridge.

Rules:
1. Nothing here imports ``world.ros2`` (the bridge's keys and CDR) or zenoh-ros2-sdk (the
   test peer): a mistake shared by the bridge and its test robots would pass every test.
2. Sources, each written out by hand:
   - data keys and graph tokens: rmw_zenoh ``docs/design.md`` ("Topic and Service name
     mapping", "Graph Cache") and ``liveliness_utils.cpp`` (``Entity::Entity``);
   - GID: ``liveliness_utils.cpp``: XXH3-128 of the whole token, ``low64`` then ``high64``,
     little-endian (``memcpy`` on a little-endian host);
   - attachment: ``attachment_helpers.cpp`` (zenoh-ext serializer: int64 seq, int64
     timestamp, then the 16-byte array after its LEB128 length 16);
   - CDR: rmw_zenoh serialises with Fast-CDR ``DDS_CDR`` in host order (``cdr.cpp``), after
     ``serialize_encapsulation`` (``type_support.cpp``): the 4 bytes ``00 01 00 00``
     (CDR_LE, options 0), then the fields in ``.msg`` order, each aligned to its own size
     (float64 to 8) counted from the end of those 4 bytes; a string is a uint32 length
     counting its NUL, its bytes, then the NUL;
   - type hashes: the RIHS01 strings ROS 2 Jazzy nodes advertise (see ``HASHES``).
3. Planar robots: positions have z = 0, orientations are about z.
"""

from __future__ import annotations

import math
import struct

import xxhash

#: RIHS01 hashes of ROS 2 Jazzy's message definitions, written out (never computed here).
#: Twist, TwistStamped and Odometry: the full strings as quoted in public rmw_zenoh client code
#: (TwistStamped's noted there as read with ``ros2 topic info -v`` from a robot); String:
#: rmw_zenoh's ``docs/design.md`` example;
#: PoseStamped: public quotes give its first 16 hex digits only; the rest is as rosbags and
#: zenoh-ros2-sdk compute it (checked equal in tests/test_ros2_sdk.py).
HASHES = {
    "std_msgs/msg/String":
        "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18",
    "geometry_msgs/msg/Twist":
        "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a",
    "geometry_msgs/msg/TwistStamped":
        "RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64",
    "geometry_msgs/msg/PoseStamped":
        "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8",
    "nav_msgs/msg/Odometry":
        "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0",
}
CMD_TYPES = {"Twist": "geometry_msgs/msg/Twist",
             "TwistStamped": "geometry_msgs/msg/TwistStamped"}
POSE_TYPES = {"PoseStamped": "geometry_msgs/msg/PoseStamped",
              "Odometry": "nav_msgs/msg/Odometry"}
#: QoS chunk of a KEEP_LAST(10) reliable volatile endpoint: only the depth differs from
#: rmw_zenoh's defaults, so only it is written (``qos_to_keyexpr``).
QOS_DEPTH_10 = "::,10:,:,:,,"
ENCAPSULATION = b"\x00\x01\x00\x00"


def dds_name(ros_type: str) -> str:
    """``geometry_msgs/msg/Twist`` -> ``geometry_msgs::msg::dds_::Twist_``."""
    pkg, msg, name = ros_type.split("/")
    return f"{pkg}::{msg}::dds_::{name}_"


def data_key(domain: int, topic: str, ros_type: str) -> str:
    """``<domain>/<topic without its leading />/<dds name>/<hash>``."""
    return f"{domain}/{topic.strip('/')}/{dds_name(ros_type)}/{HASHES[ros_type]}"


def node_token(domain: int, zid: str, node: str) -> str:
    """A node token: node id 0, entity id 0, no enclave, no namespace."""
    return f"@ros2_lv/{domain}/{zid}/0/0/NN/%/%/{node}"


def endpoint_token(domain: int, zid: str, eid: int, kind: str, node: str, topic: str,
                   ros_type: str) -> str:
    """A publisher (``MP``) or subscription (``MS``) token of node 0 (topic ``/`` -> ``%``)."""
    return (f"@ros2_lv/{domain}/{zid}/0/{eid}/{kind}/%/%/{node}/{topic.replace('/', '%')}/"
            f"{dds_name(ros_type)}/{HASHES[ros_type]}/{QOS_DEPTH_10}")


def gid(token: str) -> bytes:
    """XXH3-128 of ``token``: low 64 bits little-endian, then high 64 bits little-endian."""
    h = xxhash.xxh3_128_intdigest(token.encode())
    return struct.pack("<QQ", h & (2**64 - 1), h >> 64)


def attachment(seq: int, stamp_ns: int, gid16: bytes) -> bytes:
    """int64 LE sequence number, int64 LE timestamp (ns), 0x10, the 16 GID bytes."""
    return struct.pack("<qq", seq, stamp_ns) + b"\x10" + gid16


class _Body:
    """CDR body after the encapsulation; offsets (alignment) count from its start."""

    def __init__(self) -> None:
        self.buf = bytearray()

    def align(self, n: int) -> None:
        self.buf += b"\x00" * (-len(self.buf) % n)

    def f64(self, *values: float) -> None:
        self.align(8)
        self.buf += struct.pack(f"<{len(values)}d", *values)

    def string(self, text: str) -> None:
        raw = text.encode() + b"\x00"
        self.align(4)
        self.buf += struct.pack("<I", len(raw)) + raw

    def header(self, stamp_ns: int, frame: str) -> None:
        sec, nanosec = divmod(stamp_ns, 10**9)
        self.align(4)
        self.buf += struct.pack("<iI", sec, nanosec)  # builtin_interfaces/Time
        self.string(frame)

    def done(self) -> bytes:
        return ENCAPSULATION + bytes(self.buf)


def pose_stamped(x: float, y: float, yaw: float, stamp_ns: int, frame: str = "world") -> bytes:
    """``geometry_msgs/msg/PoseStamped``: header, then position xyz, orientation xyzw."""
    b = _Body()
    b.header(stamp_ns, frame)
    b.f64(x, y, 0.0, 0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))
    return b.done()


def odometry(x: float, y: float, yaw: float, stamp_ns: int, v_body: tuple[float, float],
             wz: float, frame: str = "odom", child: str = "base_footprint") -> bytes:
    """``nav_msgs/msg/Odometry``: header, child_frame_id, pose (7 + 36 covariance float64),
    twist in the child frame (6 + 36 covariance float64)."""
    b = _Body()
    b.header(stamp_ns, frame)
    b.string(child)
    b.f64(x, y, 0.0, 0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2), *([0.0] * 36))
    b.f64(v_body[0], v_body[1], 0.0, 0.0, 0.0, wz, *([0.0] * 36))
    return b.done()


def decode_cmd(data: bytes, ros_type: str) -> tuple[float, float, float]:
    """``(linear.x, linear.y, angular.z)`` of a CDR Twist or TwistStamped.

    Raises:
        ValueError: wrong encapsulation, or too short.
    """
    if data[:4] != ENCAPSULATION:
        raise ValueError(f"not CDR_LE: {data[:4].hex()}")
    at = 0
    if ros_type == CMD_TYPES["TwistStamped"]:
        (n,) = struct.unpack_from("<I", data, 4 + 8)  # after sec, nanosec
        at = 8 + 4 + n
        at += -at % 8
    lx, ly, _, _, _, az = struct.unpack_from("<6d", data, 4 + at)
    return lx, ly, az
