"""Wire compatibility of the ROS 2 bridge, and its pure parts.

No ROS 2 installation runs here (the live interop with zenoh-ros2-sdk, an rmw_zenoh client we
did not write, is ``tests/test_ros2_sdk.py``); this file checks compatibility against (a) the
key, token and type-hash strings that rmw_zenoh's ``docs/design.md``
documents for the ``demo_nodes_cpp`` talker/listener, (b) its documented attachment layout, and
zenoh-ext's own serialiser (``zenoh.ext.z_serialize``), and (c) CDR byte vectors: the XCDR1
little-endian layout of a Twist, and messages built and serialised by rosbags' own API.
"""

from __future__ import annotations

import math
import re
import struct
from pathlib import Path

import numpy as np
import pytest
import zenoh.ext as zext
from hypothesis import given
from hypothesis import strategies as st

from protocol.errors import ConfigError, ProtocolError
from tests.test_world_contract import SCENARIO
from world.ros2 import cdr, drive, keys
from world.ros2.bridge import BridgeCore
from world.ros2.config import parse

# From rmw_zenoh docs/design.md ("Topic and Service name mapping", "Graph Cache").
STRING_HASH = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
DOC_CHATTER = f"0/chatter/std_msgs::msg::dds_::String_/{STRING_HASH}"
DOC_NS_CHATTER = f"0/robot1/chatter/std_msgs::msg::dds_::String_/{STRING_HASH}"
DOC_LISTENER_NODE = "@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/0/NN/%/%/listener"
DOC_LISTENER_SUB = ("@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/10/MS/%/%/listener/%chatter/"
                    f"std_msgs::msg::dds_::String_/{STRING_HASH}/::,10:,:,:,,")
DOC_TALKER_PUB = ("@ros2_lv/2/8b20917502ee955ac4476e0266340d5c/0/10/MP/%/%/talker/%chatter/"
                  f"std_msgs::msg::dds_::String_/{STRING_HASH}/::,7:,:,:,,")


def test_topic_keys_match_rmw_zenoh_docs() -> None:
    assert keys.topic_key(0, "/chatter", "std_msgs/msg/String") == DOC_CHATTER
    assert keys.topic_key(0, "/robot1/chatter", "std_msgs/msg/String") == DOC_NS_CHATTER
    assert keys.type_hash("std_msgs/msg/String") == STRING_HASH


def test_liveliness_tokens_match_rmw_zenoh_docs() -> None:
    listener = keys.Node(2, "aac3178e146ba6f1fc6e6a4085e77f21", 0, "listener")
    assert listener.token() == DOC_LISTENER_NODE
    assert listener.endpoint_token(10, "MS", "/chatter", "std_msgs/msg/String") == \
        DOC_LISTENER_SUB
    talker = keys.Node(2, "8b20917502ee955ac4476e0266340d5c", 0, "talker")
    assert talker.endpoint_token(10, "MP", "/chatter", "std_msgs/msg/String", depth=7) == \
        DOC_TALKER_PUB


ALL_TYPES = (cdr.TWIST, cdr.TWIST_STAMPED, cdr.POSE_STAMPED, cdr.ODOMETRY)


@pytest.mark.parametrize("ros_type", ALL_TYPES)
def test_type_hashes_are_rihs01(ros_type: str) -> None:
    h = keys.type_hash(ros_type)
    assert h.startswith("RIHS01_") and len(h) == 7 + 64 and int(h[7:], 16) >= 0
    assert len({keys.type_hash(t) for t in ALL_TYPES}) == 4
    assert keys.ros_type_of(keys.dds_type(ros_type)) == ros_type


@given(st.integers(-2**63, 2**63 - 1), st.integers(-2**63, 2**63 - 1),
       st.binary(min_size=16, max_size=16))
def test_attachment_is_documented_layout_and_zenoh_ext(seq: int, ts: int, gid: bytes) -> None:
    data = keys.encode_attachment(seq, ts, gid)
    assert data == struct.pack("<qq", seq, ts) + bytes([16]) + gid  # design.md, "Publishers"
    assert data == zext.z_serialize((zext.Int64(seq), zext.Int64(ts), gid)).to_bytes()
    assert keys.decode_attachment(data) == (seq, ts, gid)


def test_bad_names_and_attachments_are_rejected() -> None:
    for topic in ("chatter", "/a//b", "/a/", "/a b"):
        with pytest.raises(ProtocolError):
            keys.check_topic(topic)
    with pytest.raises(ProtocolError):
        keys.decode_attachment(b"\x00" * 20)
    with pytest.raises(ProtocolError):
        keys.encode_attachment(1, 2, b"short")
    with pytest.raises(ProtocolError):
        cdr.decode_pose(b"\x00\x01\x00\x00\x01", cdr.ODOMETRY)


def test_twist_bytes_are_xcdr1_little_endian() -> None:
    # Encapsulation header CDR_LE (00 01 00 00), then six float64: linear xyz, angular xyz.
    want = b"\x00\x01\x00\x00" + struct.pack("<6d", 0.25, -0.5, 0.0, 0.0, 0.0, 1.5)
    assert cdr.encode_twist(0.25, -0.5, 1.5) == want
    assert cdr.decode_twist(want) == (0.25, -0.5, 1.5)


def test_poses_serialised_by_rosbags_decode() -> None:
    ts = keys.typestore()
    T = ts.types
    quat = T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(0.3), w=math.cos(0.3))
    pose = T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=1.5, y=-2.0, z=0.1),
                                       orientation=quat)
    header = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=12,
                                                                            nanosec=500_000_000),
                                      frame_id="mocap")
    msg = T[cdr.POSE_STAMPED](header=header, pose=pose)
    got = cdr.decode_pose(bytes(ts.serialize_cdr(msg, cdr.POSE_STAMPED)), cdr.POSE_STAMPED)
    assert (got.x, got.y, got.stamp, got.vel) == (1.5, -2.0, 12.5, None)
    assert got.yaw == pytest.approx(0.6, abs=1e-12)
    vec = T["geometry_msgs/msg/Vector3"]
    twist = T["geometry_msgs/msg/Twist"](linear=vec(x=0.2, y=0.0, z=0.0),
                                         angular=vec(x=0.0, y=0.0, z=0.4))
    odom = T[cdr.ODOMETRY](header=header, child_frame_id="base_link",
                           pose=T["geometry_msgs/msg/PoseWithCovariance"](
                               pose=pose, covariance=np.zeros(36)),
                           twist=T["geometry_msgs/msg/TwistWithCovariance"](
                               twist=twist, covariance=np.zeros(36)))
    got = cdr.decode_pose(bytes(ts.serialize_cdr(odom, cdr.ODOMETRY)), cdr.ODOMETRY)
    assert got.vel == pytest.approx((0.2 * math.cos(0.6), 0.2 * math.sin(0.6)), abs=1e-12)
    assert cdr.encode_odometry(1.5, -2.0, 0.6, 12.5, (0.2, 0.0), 0.4)[:4] == b"\x00\x01\x00\x00"


finite = st.floats(-10, 10, allow_nan=False)
angle = st.floats(-10, 10, allow_nan=False)


@given(finite, finite, angle)
def test_holonomic_is_a_rotation(vx: float, vy: float, yaw: float) -> None:
    body = drive.holonomic([[vx, vy]], np.array([yaw]))[0]
    assert body[2] == 0.0
    assert math.hypot(body[0], body[1]) == pytest.approx(math.hypot(vx, vy), abs=1e-9)
    c, s = math.cos(yaw), math.sin(yaw)
    assert (c * body[0] - s * body[1], s * body[0] + c * body[1]) == \
        pytest.approx((vx, vy), abs=1e-9)


@given(finite, finite, angle)
def test_unicycle_respects_limits(vx: float, vy: float, yaw: float) -> None:
    lim = drive.DriveLimits(max_linear=0.3, max_angular=1.5, k_turn=2.0, align_angle=0.4)
    v, side, w = drive.unicycle([[vx, vy]], np.array([yaw]), lim)[0]
    assert side == 0.0 and 0.0 <= v <= 0.3 and abs(w) <= 1.5
    err = float(drive.wrap(math.atan2(vy, vx) - yaw))
    if math.hypot(vx, vy) == 0:
        assert v == 0.0 and w == 0.0
    elif abs(err) > 0.4:
        assert v == 0.0 and w * err > 0  # turns towards the command, in place
    else:
        assert v == pytest.approx(min(math.hypot(vx, vy) * math.cos(err), 0.3), abs=1e-12)


def _config(tmp_path: Path, extra: str = "", robots: str | None = None) -> str:
    (tmp_path / "contract.toml").write_text(SCENARIO, encoding="utf-8")
    robots = robots if robots is not None else "".join(
        f'[[robots]]\nid = {i}\npose_topic = "/r{i}/pose"\ncmd_topic = "/r{i}/cmd_vel"\n'
        f'drive = "{"holonomic" if i else "unicycle"}"\n' for i in range(2))
    return f'[bridge]\nscenario = "contract.toml"\nstale_after = 0.5\n{extra}\n{robots}'


def test_config_errors_name_the_key(tmp_path: Path) -> None:
    cases = {"unknown key(s) bogus": _config(tmp_path, "bogus = 1"),
             "robot ids must be 0..": _config(tmp_path, robots='[[robots]]\nid = 3\n'
                                              'pose_topic = "/a"\ncmd_topic = "/b"\n'),
             "pose_topic": _config(tmp_path, robots='[[robots]]\nid = 0\n'
                                   'pose_topic = "a"\ncmd_topic = "/b"\n'),
             "drive": _config(tmp_path, robots='[[robots]]\nid = 0\npose_topic = "/a"\n'
                              'cmd_topic = "/b"\ndrive = "tank"\n'),
             "[bridge].cmd_type: 'TwistStampd' is not one of Twist, TwistStamped":
                 _config(tmp_path, 'cmd_type = "TwistStampd"'),
             "robots[0].cmd_type: 3 is not one of": _config(
                 tmp_path, robots='[[robots]]\nid = 0\npose_topic = "/a"\ncmd_topic = "/b"\n'
                 'cmd_type = 3\n'),
             "robots[0]: unknown key(s) cmd_typ;": _config(
                 tmp_path, robots='[[robots]]\nid = 0\npose_topic = "/a"\ncmd_topic = "/b"\n'
                 'cmd_typ = "Twist"\n'),
             "robots[0]: missing key(s) cmd_topic": _config(
                 tmp_path, robots='[[robots]]\nid = 0\npose_topic = "/a"\n'),
             "[bridge].cmd_frame: 'base link' must have no spaces":
                 _config(tmp_path, 'cmd_frame = "base link"'),
             "robots[0].pose_type: ['Odometry'] is not one of": _config(
                 tmp_path, robots='[[robots]]\nid = 0\npose_topic = "/a"\ncmd_topic = "/b"\n'
                 'pose_type = ["Odometry"]\n')}
    for needle, text in cases.items():
        with pytest.raises(ConfigError, match=re.escape(needle)) as err:
            parse(text, "<t>", tmp_path)
        assert "\n" not in str(err.value)


def test_cmd_type_defaults_and_overrides(tmp_path: Path) -> None:
    robots = ('[[robots]]\nid = 0\npose_topic = "/a"\ncmd_topic = "/b"\n'
              '[[robots]]\nid = 1\npose_topic = "/c"\ncmd_topic = "/d"\ncmd_type = "Twist"\n'
              'cmd_frame = "base_footprint"\n')
    plain = parse(_config(tmp_path, robots=robots), "<t>", tmp_path)
    assert [(r.cmd_type, r.cmd_frame) for r in plain.robots] == \
        [("Twist", "base_link"), ("Twist", "base_footprint")]
    stamped = parse(_config(tmp_path, 'cmd_type = "TwistStamped"\ncmd_frame = ""',
                            robots=robots), "<t>", tmp_path)
    assert [(r.cmd_ros_type, r.cmd_frame) for r in stamped.robots] == \
        [(cdr.TWIST_STAMPED, ""), (cdr.TWIST, "base_footprint")]


def test_stale_pose_and_gone_agent_get_zero_twist(tmp_path: Path) -> None:
    core = BridgeCore(parse(_config(tmp_path), "<t>", tmp_path))
    got: list[np.ndarray] = []
    core.on_twists = got.append
    for i in range(2):
        core.handle_pose(i, cdr.encode_pose_stamped(float(i), 0.0, math.pi / 2, 1.0), now=10.0)
    assert core.poses_seen.is_set()
    for i in range(2):
        core.cmd_vel[i], core.cmd_at[i] = (0.0, 0.4), 10.0
    core.step(10.1)
    np.testing.assert_allclose(got[-1][0], [0.4, 0.0, 0.0], atol=1e-12)  # unicycle, aligned
    np.testing.assert_allclose(got[-1][1], [0.4, 0.0, 0.0], atol=1e-12)  # holonomic, rotated
    core.set_liveliness(core.keys.alive(1), True)
    core.set_liveliness(core.keys.alive(1), False)  # agent 1 gone
    core.step(10.2)
    assert got[-1][0, 0] == pytest.approx(0.4) and not got[-1][1].any()
    core.step(10.0 + 0.51)  # robot 0's pose is now older than stale_after
    assert not got[-1].any()
    state = core.state()
    assert not state.vel.any() and state.pos.tolist() == [[0.0, 0.0], [1.0, 0.0]]


def test_readme_worked_config_parses(tmp_path: Path) -> None:
    """The three-TurtleBot config of deploy/bridges/README.md is valid as printed."""
    text = (Path(__file__).resolve().parents[1] / "deploy/bridges/README.md").read_text()
    blocks = re.findall(r"```toml\n(.*?)```", text, flags=re.S)
    assert len(blocks) == 2, "README should hold the scenario and the bridge config"
    (tmp_path / "lab3.toml").write_text(blocks[0], encoding="utf-8")
    cfg = parse(blocks[1], "<README>", tmp_path)
    assert [r.pose_topic for r in cfg.robots] == [f"/vrpn_mocap/tb{k}/pose" for k in (1, 2, 3)]
    assert cfg.scenario.n == 3 and cfg.zenoh["mode"] == "client"
    assert cfg.scenario.control.v_max <= cfg.drive.max_linear
    # A stock Jazzy TurtleBot3 subscribes to TwistStamped (enable_stamped_cmd_vel: true).
    assert {r.cmd_ros_type for r in cfg.robots} == {cdr.TWIST_STAMPED}
