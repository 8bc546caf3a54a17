"""Interop with an rmw_zenoh client we did not write: ``zenoh-ros2-sdk`` (PyPI).

The SDK computes RIHS01 hashes with its own code from ``.msg`` definitions, builds its own keys,
liveliness tokens and attachments; it serialises CDR with rosbags, as we do. Here it
1. computes the type hashes of our four types from the ROS definitions: they equal ours;
2. publishes a PoseStamped (as motion capture would) that the bridge reads into its state;
3. subscribes to the bridge's Twist on ``cmd_vel`` and receives the body-frame command.

The ``.msg`` texts below are the ROS 2 Jazzy definitions (comments dropped; RIHS01 ignores them).
"""

from __future__ import annotations

import math
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from deploy.zenoh.config import session_config
from protocol import Command
from tests import world_contract as contract
from tests.procs import Proc, endpoint, free_port
from tests.test_world_contract import SCENARIO
from world.ros2 import cdr, keys

MSGS = {
    "builtin_interfaces/msg/Time": "int32 sec\nuint32 nanosec\n",
    "std_msgs/msg/Header": "builtin_interfaces/Time stamp\nstring frame_id\n",
    "std_msgs/msg/String": "string data\n",
    "geometry_msgs/msg/Vector3": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/msg/Point": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/msg/Quaternion": "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
    "geometry_msgs/msg/Pose": "Point position\nQuaternion orientation\n",
    "geometry_msgs/msg/PoseStamped": "std_msgs/Header header\nPose pose\n",
    "geometry_msgs/msg/Twist": "Vector3  linear\nVector3  angular\n",
    "geometry_msgs/msg/PoseWithCovariance": "Pose pose\nfloat64[36] covariance\n",
    "geometry_msgs/msg/TwistWithCovariance": "Twist twist\nfloat64[36] covariance\n",
    "nav_msgs/msg/Odometry": ("std_msgs/Header header\nstring child_frame_id\n"
                              "geometry_msgs/PoseWithCovariance pose\n"
                              "geometry_msgs/TwistWithCovariance twist\n"),
}
X, Y, YAW = 3.0, -2.0, math.pi / 2


@pytest.fixture(scope="module")
def registry(tmp_path_factory: pytest.TempPathFactory) -> object:
    from zenoh_ros2_sdk.message_registry import get_registry

    root = tmp_path_factory.mktemp("msgs")
    for name, text in MSGS.items():
        path = root / f"{name}.msg"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")
    return get_registry(str(root))


@pytest.mark.parametrize("ros_type", ["std_msgs/msg/String", cdr.TWIST, cdr.POSE_STAMPED,
                                      cdr.ODOMETRY])
def test_sdk_type_hash_equals_ours(registry: object, ros_type: str) -> None:
    from zenoh_ros2_sdk.utils import get_type_hash, load_dependencies_recursive

    deps = load_dependencies_recursive(ros_type, MSGS[ros_type], registry)
    assert get_type_hash(ros_type, msg_definition=MSGS[ros_type], dependencies=deps) == \
        keys.type_hash(ros_type)


@pytest.fixture()
def bridge(tmp_path: Path) -> Iterator[tuple[Proc, str]]:
    (tmp_path / "contract.toml").write_text(SCENARIO, encoding="utf-8")
    ep = endpoint(free_port())
    cfg = tmp_path / "bridge.toml"
    cfg.write_text(f'[bridge]\nswarm = "sdk"\nscenario = "contract.toml"\npose_wait = 30.0\n'
                   f'[zenoh]\nmode = "router"\nlisten = ["{ep}"]\n'
                   f'[[robots]]\nid = 0\npose_topic = "/mocap/r0/pose"\n'
                   f'cmd_topic = "/r0/cmd_vel"\ndrive = "holonomic"\n', encoding="utf-8")
    with Proc(["bridge", "ros2", str(cfg), "--status-every", "0"]) as proc:
        yield proc, ep


@pytest.mark.integration
def test_sdk_pose_in_twist_out(registry: object, bridge: tuple[Proc, str]) -> None:
    from zenoh_ros2_sdk import ROS2Publisher, ROS2Subscriber
    from zenoh_ros2_sdk.session import ZenohSession

    proc, ep = bridge
    port = int(ep.rsplit(":", 1)[1])
    cond = threading.Condition()
    twists: list[tuple[float, float, float]] = []

    def on_twist(msg: object) -> None:
        with cond:
            twists.append((msg.linear.x, msg.linear.y, msg.angular.z))  # type: ignore[attr-defined]
            cond.notify_all()

    stop = threading.Event()
    pub = sub = streamer = None
    try:
        # Definitions come from the registry (the .msg files above), nested types included.
        pub = ROS2Publisher("/mocap/r0/pose", cdr.POSE_STAMPED, node_name="mocap",
                            router_port=port)
        sub = ROS2Subscriber("/r0/cmd_vel", cdr.TWIST, on_twist, node_name="robot",
                             router_port=port)
        types = pub.session_mgr.store.types

        def stream() -> None:  # motion capture at 100 Hz, robot standing still
            k = 0
            while not stop.wait(0.01):
                k += 1
                sec, nsec = divmod(k * 10_000_000, 1_000_000_000)
                pub.publish(
                    header=types["std_msgs/msg/Header"](
                        stamp=types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec),
                        frame_id="world"),
                    pose=types["geometry_msgs/msg/Pose"](
                        position=types["geometry_msgs/msg/Point"](x=X, y=Y, z=0.0),
                        orientation=types["geometry_msgs/msg/Quaternion"](
                            x=0.0, y=0.0, z=math.sin(YAW / 2), w=math.cos(YAW / 2))))
        streamer = threading.Thread(target=stream, daemon=True)
        streamer.start()
        proc.wait_for(r"^READY bridge swarm=sdk n=1 domain=0")
        with zenoh.open(session_config("client", connect=[ep])) as probe:
            tokens = [str(r.ok.key_expr) for r in probe.liveliness().get("@ros2_lv/0/**",
                                                                         timeout=5.0)]
        # The SDK's own subscription token parses as rmw_zenoh's, with what the bridge sends.
        ms = [e for e in map(keys.parse_endpoint, tokens)
              if e is not None and e.kind == "MS" and e.topic == "/r0/cmd_vel"]
        assert [(e.node, e.ros_type, e.type_hash) for e in ms] == \
            [("/robot", cdr.TWIST, keys.type_hash(cdr.TWIST))], tokens
        with contract.ZenohPort(session_config("client", connect=[ep]), "sdk") as world:
            state = world.advance(0.1)
            assert state.pos.tolist() == [[X, Y]] and not state.vel.any()
            with cond:  # the bridge streams zero Twists while nothing is commanded
                assert cond.wait_for(lambda: bool(twists), timeout=10.0)
                assert twists[-1] == (0.0, 0.0, 0.0)
            for seq in range(1, 100):  # north at 0.5: for a robot facing north, forward 0.5
                world.command(Command(id=0, seq=seq, t=0.0, vel=(0.0, 0.5)))
                with cond:
                    if cond.wait_for(lambda: twists[-1][0] > 0, timeout=0.05):
                        break
            with cond:
                vx, vy, wz = twists[-1]
        assert vx == pytest.approx(0.5, abs=1e-12) and abs(vy) < 1e-12 and wz == 0.0
    finally:
        stop.set()
        if streamer is not None:
            streamer.join(5)  # no publish may race the publisher's close
        for end in (pub, sub):
            if end is not None:
                end.close()
        if ZenohSession._instance is not None:
            ZenohSession._instance.close()
    assert proc.stop() == 0, proc.output
    # The SDK's own MS token for /r0/cmd_vel advertises the type and hash the bridge sends,
    # and its tokens are of rmw_zenoh's form (none rejected by the bridge's graph watch).
    assert "WARNING" not in proc.output and "rejected graph" not in proc.output, proc.output
