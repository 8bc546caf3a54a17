"""The bridge's wire bytes against vectors written by hand, not produced by our code or the peer.

Every expected value below is a literal, with where each byte comes from:
- key expressions and graph tokens: rmw_zenoh ``docs/design.md`` ("Topic and Service name
  mapping": ``<domain>/<topic>/<pkg>::msg::dds_::<Name>_/<hash>``; "Graph Cache": ``@ros2_lv/
  <domain>/<zid>/<nid>/<eid>/<kind>/<enclave>/<namespace>/<node>/<topic>/<type>/<hash>/<qos>``,
  ``/`` -> ``%``, only non-default QoS fields written) and ``liveliness_utils.cpp``;
- type hashes: the RIHS01 strings ROS 2 Jazzy graphs advertise, quoted in ``tests.ros2_wire_sim``
  (``HASHES``) with their sources;
- GIDs: rmw_zenoh's own ``simplified_xxhash3.cpp`` (ros2/rmw_zenoh rolling, commit bfc065f,
  2024-10-16), compiled on its own and run on the token strings below, printing the 16 bytes
  as ``Entity::Entity`` lays them out (``memcpy`` of ``low64``, then of ``high64``, x86-64);
- CDR: ROS's ``.msg`` definitions (field order) and Fast-CDR's ``DDS_CDR`` layout, which
  rmw_zenoh uses (``cdr.cpp``, ``type_support.cpp``): encapsulation ``00 01 00 00`` (CDR_LE,
  options 0), every field aligned to its size (float64: 8, int32/uint32: 4) counted from the
  end of the encapsulation, a string as uint32 length (with its NUL), bytes, NUL. IEEE-754
  float64 little-endian: 0.25 = ``00 00 00 00 00 00 d0 3f``, -0.5 = ``.. e0 bf``, 1.5 =
  ``.. f8 3f``, 1.0 = ``.. f0 3f``, 2.0 = ``.. 00 40``, -2.0 = ``.. 00 c0``, 3.0 = ``.. 08 40``,
  0.5 = ``.. e0 3f``.
The test robots' own encoder (``tests.ros2_wire_sim``) is held to the same vectors.
"""

from __future__ import annotations

import math

import pytest

from tests import ros2_wire_sim as sim
from world.ros2 import cdr, keys
from world.ros2.graph import CmdTypeWatch, Sent

TWIST_HASH = "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a"
STAMPED_HASH = "RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64"
STRING_HASH = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
ODOM_HASH = "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0"
#: Publicly quoted: the first 16 hex digits; the rest as rosbags and zenoh-ros2-sdk compute it.
POSE_HASH = "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8"
ZID = "1f2e3d4c5b6a79880123456789abcdef"
Z8 = "00" * 8  # float64 0.0


def hx(text: str) -> bytes:
    """Bytes from hex written a field a line; ``#`` starts a comment."""
    return bytes.fromhex("".join(line.split("#")[0] for line in text.splitlines()))


# geometry_msgs/msg/Twist: Vector3 linear, Vector3 angular (float64 x, y, z each).
TWIST = hx(f"""
00 01 00 00              # encapsulation: CDR_LE, options 0
0000000000 00 d0 3f      # linear.x = 0.25 (offset 0, 8-aligned)
0000000000 00 e0 bf      # linear.y = -0.5
{Z8}                     # linear.z
{Z8}                     # angular.x
{Z8}                     # angular.y
0000000000 00 f8 3f      # angular.z = 1.5
""")

# geometry_msgs/msg/TwistStamped: std_msgs/Header header (builtin_interfaces/Time stamp
# {int32 sec, uint32 nanosec}, string frame_id), Twist twist.
TWIST_STAMPED = hx(f"""
00 01 00 00              # encapsulation
00 f1 53 65              # header.stamp.sec = 1700000000 = 0x6553f100 (offset 0)
80 b2 e6 0e              # header.stamp.nanosec = 250000000 = 0x0ee6b280 (offset 4)
0a 00 00 00              # header.frame_id length 10 = 9 chars + NUL (offset 8)
62 61 73 65 5f 6c 69 6e 6b 00   # "base_link" NUL (offsets 12..21)
00 00                    # padding: twist.linear.x is float64, next 8-aligned offset is 24
0000000000 00 d0 3f      # twist.linear.x = 0.25
0000000000 00 e0 bf      # twist.linear.y = -0.5
{Z8}                     # twist.linear.z
{Z8}                     # twist.angular.x
{Z8}                     # twist.angular.y
0000000000 00 f8 3f      # twist.angular.z = 1.5
""")

# geometry_msgs/msg/PoseStamped: Header header, Pose pose (Point position {x, y, z},
# Quaternion orientation {x, y, z, w}).
POSE_STAMPED = hx(f"""
00 01 00 00              # encapsulation
0c 00 00 00              # header.stamp.sec = 12
00 65 cd 1d              # header.stamp.nanosec = 500000000 = 0x1dcd6500
06 00 00 00              # header.frame_id length 6
6d 6f 63 61 70 00        # "mocap" NUL (offsets 12..17)
00 00 00 00 00 00        # padding to offset 24
0000000000 00 f8 3f      # pose.position.x = 1.5
0000000000 00 00 c0      # pose.position.y = -2.0
{Z8}                     # pose.position.z
{Z8}                     # pose.orientation.x
{Z8}                     # pose.orientation.y
0000000000 00 f0 3f      # pose.orientation.z = 1.0 (w = 0: yaw = pi)
{Z8}                     # pose.orientation.w
""")

# nav_msgs/msg/Odometry: Header header, string child_frame_id, PoseWithCovariance pose
# {Pose pose, float64[36] covariance}, TwistWithCovariance twist {Twist twist, float64[36]
# covariance}; fixed arrays carry no length.
ODOMETRY = hx(f"""
00 01 00 00              # encapsulation
03 00 00 00              # header.stamp.sec = 3
00 00 00 00              # header.stamp.nanosec = 0
05 00 00 00              # header.frame_id length 5
6f 64 6f 6d 00           # "odom" NUL (offsets 12..16)
00 00 00                 # padding: the next string length is uint32, 4-aligned offset 20
0f 00 00 00              # child_frame_id length 15
62 61 73 65 5f 66 6f 6f 74 70 72 69 6e 74 00   # "base_footprint" NUL (offsets 24..38)
00                       # padding to offset 40
0000000000 00 00 40      # pose.pose.position.x = 2.0
0000000000 00 08 40      # pose.pose.position.y = 3.0
{Z8}                     # pose.pose.position.z
{Z8}                     # pose.pose.orientation.x
{Z8}                     # pose.pose.orientation.y
0000000000 00 f0 3f      # pose.pose.orientation.z = 1.0 (w = 0: yaw = pi)
{Z8}                     # pose.pose.orientation.w
0000000000 00 f0 3f      # pose.covariance[0] = 1.0 (a decoder off by a field would read it)
{Z8 * 35}                # pose.covariance[1..35]
0000000000 00 e0 3f      # twist.twist.linear.x = 0.5 (body frame)
{Z8}                     # twist.twist.linear.y
{Z8}                     # twist.twist.linear.z
{Z8}                     # twist.twist.angular.x
{Z8}                     # twist.twist.angular.y
0000000000 00 00 c0      # twist.twist.angular.z = -2.0
{Z8 * 35}                # twist.covariance[0..34]
0000000000 00 00 40      # twist.covariance[35] = 2.0
""")


def test_vector_sizes_follow_the_layout() -> None:
    # 4 + 6*8; 4 + 24 (header, padded) + 6*8; 4 + 24 + 7*8; 4 + 40 + (7+36+6+36)*8.
    assert [len(v) for v in (TWIST, TWIST_STAMPED, POSE_STAMPED, ODOMETRY)] == [52, 76, 84, 724]


def test_twist_bytes() -> None:
    assert cdr.encode_twist(0.25, -0.5, 1.5) == TWIST
    assert cdr.decode_twist(TWIST) == (0.25, -0.5, 1.5)
    assert cdr.encode_cmd(cdr.TWIST, (0.25, -0.5, 1.5), 1, "ignored") == TWIST
    assert sim.decode_cmd(TWIST, sim.CMD_TYPES["Twist"]) == (0.25, -0.5, 1.5)


def test_twist_stamped_bytes() -> None:
    stamp_ns = 1_700_000_000 * 10**9 + 250_000_000
    assert cdr.encode_twist_stamped(0.25, -0.5, 1.5, stamp_ns, "base_link") == TWIST_STAMPED
    assert cdr.encode_cmd(cdr.TWIST_STAMPED, (0.25, -0.5, 1.5), stamp_ns, "base_link") == \
        TWIST_STAMPED
    assert cdr.decode_twist_stamped(TWIST_STAMPED) == ((0.25, -0.5, 1.5), stamp_ns, "base_link")
    assert sim.decode_cmd(TWIST_STAMPED, sim.CMD_TYPES["TwistStamped"]) == (0.25, -0.5, 1.5)


def test_pose_stamped_bytes_decode() -> None:
    pose = cdr.decode_pose(POSE_STAMPED, cdr.POSE_STAMPED)
    assert (pose.x, pose.y, pose.stamp, pose.vel) == (1.5, -2.0, 12.5, None)
    assert pose.yaw == pytest.approx(math.pi, abs=1e-15)
    # Our encoder with yaw = 0 (orientation 0 0 0 1) is the same bytes with z/w swapped.
    yaw0 = POSE_STAMPED[:-16] + bytes(8) + bytes.fromhex("000000000000f03f")
    assert cdr.encode_pose_stamped(1.5, -2.0, 0.0, 12.5, "mocap") == yaw0
    assert sim.pose_stamped(1.5, -2.0, 0.0, 12_500_000_000, "mocap") == yaw0


def test_odometry_bytes_decode() -> None:
    odom = cdr.decode_pose(ODOMETRY, cdr.ODOMETRY)
    assert (odom.x, odom.y, odom.stamp) == (2.0, 3.0, 3.0)
    assert odom.yaw == pytest.approx(math.pi, abs=1e-15)
    assert odom.vel == pytest.approx((-0.5, 0.0), abs=1e-15)  # body +x at yaw pi is west
    # The sim's encoder (covariances zero) against the same layout:
    want, pose_at = bytearray(ODOMETRY), 4 + 40  # encapsulation + body offset of the pose
    want[pose_at + 7 * 8: pose_at + 8 * 8] = bytes(8)  # pose.covariance[0] = 0
    want[-8:] = bytes(8)                               # twist.covariance[35] = 0
    want[pose_at + 5 * 8: pose_at + 7 * 8] = bytes(8) + bytes.fromhex("000000000000f03f")  # yaw 0
    assert sim.odometry(2.0, 3.0, 0.0, 3 * 10**9, (0.5, 0.0), -2.0) == bytes(want)


def test_cmd_vel_keys_and_tokens_written_out() -> None:
    assert keys.topic_key(0, "/tb1/cmd_vel", cdr.TWIST_STAMPED) == \
        f"0/tb1/cmd_vel/geometry_msgs::msg::dds_::TwistStamped_/{STAMPED_HASH}"
    assert keys.topic_key(7, "/cmd_vel", cdr.TWIST) == \
        f"7/cmd_vel/geometry_msgs::msg::dds_::Twist_/{TWIST_HASH}"
    bridge = keys.Node(0, ZID, 0, "tfa_bridge")
    assert bridge.token() == f"@ros2_lv/0/{ZID}/0/0/NN/%/%/tfa_bridge"
    assert bridge.endpoint_token(1, "MP", "/tb1/cmd_vel", cdr.TWIST_STAMPED) == (
        f"@ros2_lv/0/{ZID}/0/1/MP/%/%/tfa_bridge/%tb1%cmd_vel/"
        f"geometry_msgs::msg::dds_::TwistStamped_/{STAMPED_HASH}/::,10:,:,:,,")
    # The pose side: the bridge's MS token, and the any-hash key it subscribes with.
    assert bridge.endpoint_token(2, "MS", "/vrpn_mocap/tb1/pose", cdr.POSE_STAMPED) == (
        f"@ros2_lv/0/{ZID}/0/2/MS/%/%/tfa_bridge/%vrpn_mocap%tb1%pose/"
        f"geometry_msgs::msg::dds_::PoseStamped_/{POSE_HASH}/::,10:,:,:,,")
    assert keys.topic_key_any_hash(0, "/tb1/odom", cdr.ODOMETRY) == \
        "0/tb1/odom/nav_msgs::msg::dds_::Odometry_/*"
    assert keys.topic_key(0, "/tb1/odom", cdr.ODOMETRY) == \
        f"0/tb1/odom/nav_msgs::msg::dds_::Odometry_/{ODOM_HASH}"
    for t, h in [(cdr.TWIST, TWIST_HASH), (cdr.TWIST_STAMPED, STAMPED_HASH),
                 ("std_msgs/msg/String", STRING_HASH), (cdr.ODOMETRY, ODOM_HASH),
                 (cdr.POSE_STAMPED, POSE_HASH)]:
        assert keys.type_hash(t) == h == sim.HASHES[t]
    assert sim.data_key(0, "/tb1/cmd_vel", cdr.TWIST_STAMPED) == \
        keys.topic_key(0, "/tb1/cmd_vel", cdr.TWIST_STAMPED)


#: (token, GID printed by rmw_zenoh's simplified_xxhash3.cpp): the design document's talker
#: (184 chars), a bridge publisher (203) and one past XXH3's 240-byte mid-size path (259).
GIDS = [
    (f"@ros2_lv/2/8b20917502ee955ac4476e0266340d5c/0/10/MP/%/%/talker/%chatter/"
     f"std_msgs::msg::dds_::String_/{STRING_HASH}/::,7:,:,:,,",
     "ac170f31eadcd9ff0cd86d7a17907d1c"),
    (f"@ros2_lv/0/{ZID}/0/1/MP/%/%/tfa_bridge/%tb1%cmd_vel/"
     f"geometry_msgs::msg::dds_::TwistStamped_/{STAMPED_HASH}/::,10:,:,:,,",
     "d1e0ada6f21f8451383a01da449074ac"),
    (f"@ros2_lv/0/{ZID}/0/3/MP/%/%/tfa_bridge/%a_rather_long_namespace_for_one_lab"
     f"%with_a_second_level%tb1%cmd_vel/geometry_msgs::msg::dds_::TwistStamped_/"
     f"{STAMPED_HASH}/::,10:,:,:,,",
     "494819c2fe44ece8bc6eb5f95a789592"),
]


@pytest.mark.parametrize(("token", "gid"), GIDS)
def test_gid_is_rmw_zenohs_hash_of_the_token(token: str, gid: str) -> None:
    assert keys.gid_of(token).hex() == gid
    assert sim.gid(token).hex() == gid


def test_attachment_bytes() -> None:
    gid = bytes(range(16))
    want = hx("""
    05 00 00 00 00 00 00 00   # int64 sequence_number = 5
    00 f1 53 65 00 00 00 00   # int64 source_timestamp = 0x6553f100 ns
    10                        # LEB128 length of the GID array: 16
    000102030405060708090a0b0c0d0e0f   # the GID
    """)
    assert keys.encode_attachment(5, 0x6553F100, gid) == want == sim.attachment(5, 0x6553F100, gid)


#: A stock Jazzy TurtleBot3 in namespace /tb1: turtlebot3_node subscribes to cmd_vel with
#: KeepLast(10) (turtlebot3_node/src/turtlebot3.cpp) as TwistStamped
#: (turtlebot3_bringup/param/burger.yaml: enable_stamped_cmd_vel: true).
TB3_SUB = (f"@ros2_lv/0/{ZID}/0/12/MS/%/%tb1/turtlebot3_node/%tb1%cmd_vel/"
           f"geometry_msgs::msg::dds_::TwistStamped_/{STAMPED_HASH}/::,10:,:,:,,")


def test_graph_token_parses() -> None:
    ep = keys.parse_endpoint(TB3_SUB)
    assert ep == keys.Endpoint(0, ZID, "MS", "/tb1/turtlebot3_node", "/tb1/cmd_vel",
                               cdr.TWIST_STAMPED, STAMPED_HASH)
    assert keys.parse_endpoint(f"@ros2_lv/0/{ZID}/0/0/NN/%/%tb1/turtlebot3_node") is None
    root = keys.parse_endpoint(GIDS[0][0])
    assert root is not None and (root.node, root.topic, root.kind) == \
        ("/talker", "/chatter", "MP")


def test_watch_warns_once_per_robot_on_a_type_mismatch() -> None:
    watch = CmdTypeWatch(0, [Sent(0, "/tb1/cmd_vel", cdr.TWIST),
                             Sent(1, "/tb2/cmd_vel", cdr.TWIST_STAMPED)])
    line = watch.feed(TB3_SUB)
    assert line is not None and "\n" not in line
    assert "robot 0" in line and "/tb1/turtlebot3_node" in line and \
        "geometry_msgs/msg/TwistStamped" in line and 'cmd_type = "TwistStamped"' in line
    assert watch.feed(TB3_SUB) is None and watch.warned == {0}  # once
    tb2 = TB3_SUB.replace("tb1", "tb2")
    assert watch.feed(tb2) is None  # robot 1 is sent TwistStamped: it matches
    humble = tb2.replace(STAMPED_HASH, "TypeHashNotSupported")
    assert "other type hash" in (watch.feed(humble) or "")
    assert watch.warned == {0, 1}
    for ignored in (TB3_SUB.replace("/MS/", "/MP/").replace("tb1", "tb3"),  # publisher
                    TB3_SUB.replace("@ros2_lv/0/", "@ros2_lv/1/").replace("tb1", "tb3"),
                    TB3_SUB.replace("%cmd_vel", "%odom").replace("tb1", "tb3")):
        assert CmdTypeWatch(0, [Sent(0, "/tb3/cmd_vel", cdr.TWIST)]).feed(ignored) is None


def test_bad_graph_tokens_raise() -> None:
    from protocol.errors import ProtocolError

    for bad in ("@ros2_lv/0/x", TB3_SUB.replace("/MS/", "/XX/"),
                TB3_SUB.replace("geometry_msgs::msg::dds_::TwistStamped_", "TwistStamped")):
        with pytest.raises(ProtocolError):
            keys.parse_endpoint(bad)
