"""The world contract against ``tfa bridge ros2`` driving simulated unicycles over rmw_zenoh.

Real processes: the bridge (a Zenoh router on a free loopback port), ``tests.ros2_sim`` (eight
kinematic unicycles publishing Odometry and taking Twist on rmw_zenoh keys), and the contract's
``ZenohPort`` client. The contract scenario is ``tests.test_world_contract.SCENARIO``.

Tolerance: the bridge samples real(istic) poses, published every 10 ms by another process, so a
position in a state is up to one pose period plus transport and scheduling latency old; the
port's tolerance is ``TOLERANCE`` units, i.e. 100 ms of latency at the bridge scenario's
1 unit/s (on this shared 2-core machine, stalls of 200 ms happen under load), not the
simulators' 1e-9.
"""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from deploy.zenoh.config import session_config
from tests import ros2_wire_sim as wire
from tests import world_contract as contract
from tests.procs import Proc, endpoint, free_port
from tests.test_world_contract import SCENARIO as WORLD_SCENARIO

#: The contract scenario with a 2 s command watchdog: a contract check sends one command and
#: waits for the body to move with it; a unicycle first turns in place (up to ~0.6 s, longer
#: when this shared machine stalls its processes), which can leave too little of a 1 s
#: watchdog for the body to be seen moving.
#: And v_max 1 (lab robots are slow): a stalled process then costs half the position error.
assert "watchdog = 1.0" in WORLD_SCENARIO and "v_max = 2.0" in WORLD_SCENARIO
SCENARIO = WORLD_SCENARIO.replace("watchdog = 1.0", "watchdog = 2.0").replace("v_max = 2.0",
                                                                              "v_max = 1.0")

TOLERANCE = 0.1
N = 8


def bridge_toml(listen: str, drive: str = "unicycle", pose_type: str = "Odometry",
                cmd_type: str = "Twist") -> str:
    lines = ['[bridge]', 'swarm = "contract"', 'scenario = "contract.toml"',
             'stale_after = 0.5', 'pose_wait = 30.0', f'cmd_type = "{cmd_type}"', '',
             '[zenoh]', 'mode = "router"', f'listen = ["{listen}"]', '',
             '[drive]', 'max_linear = 2.5', 'max_angular = 8.0', 'k_turn = 8.0',
             'align_angle = 0.3', '']
    for i in range(N):
        lines += ['[[robots]]', f'id = {i}', f'pose_topic = "/r{i}/odom"',
                  f'pose_type = "{pose_type}"', f'cmd_topic = "/r{i}/cmd_vel"',
                  f'drive = "{drive}"', '']
    return "\n".join(lines)


#: (drive, pose type, command type) of the robots behind the bridge: unicycles with Odometry
#: taking Twist (a TurtleBot3 before Jazzy), holonomic robots under motion capture (PoseStamped,
#: velocity by finite differences) taking TwistStamped.
ROBOTS = {"unicycle-odometry-twist": ("unicycle", "Odometry", "Twist"),
          "holonomic-posestamped-twiststamped": ("holonomic", "PoseStamped", "TwistStamped")}


@pytest.fixture(scope="module", params=list(ROBOTS))
def bridge_port(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
                ) -> Iterator[contract.ZenohPort]:
    folder = tmp_path_factory.mktemp("ros2")
    (folder / "contract.toml").write_text(SCENARIO, encoding="utf-8")
    ep = endpoint(free_port())
    config = folder / "bridge.toml"
    config.write_text(bridge_toml(ep, *ROBOTS[request.param]), encoding="utf-8")
    with Proc(["bridge", "ros2", str(config), "--status-every", "0"]) as bridge, \
         Proc([sys.executable, "-m", "tests.ros2_sim", str(config), "--connect", ep],
              raw=True) as sim:
        sim.wait_for(r"^READY ros2_sim n=8")
        bridge.wait_for(r"^READY bridge swarm=contract n=8 domain=0")
        with contract.ZenohPort(session_config("client", connect=[ep]), "contract") as port:
            port.tolerance = TOLERANCE
            yield port
        code = bridge.stop()
        assert code == 0, bridge.output
        assert "FINAL bridge stats=" in bridge.output
        assert "WARNING" not in bridge.output, bridge.output  # the sim takes what is sent
        assert sim.stop() == 0, sim.output


@pytest.mark.integration
@pytest.mark.parametrize("check", list(contract.CHECKS))
def test_contract_through_bridge(bridge_port: contract.ZenohPort, check: str) -> None:
    result = contract.CHECKS[check](bridge_port)
    if check == "check_sense_matches_ground_truth":
        assert isinstance(result, dict)
        assert result["sensed"] > 0 and result["beyond"] > 0 and result["obstacles"] > 0, result


def test_config_file_is_valid(tmp_path: Path) -> None:
    """The config this file writes parses (guards the fixture against config drift)."""
    from world.ros2.config import parse

    (tmp_path / "contract.toml").write_text(SCENARIO, encoding="utf-8")
    cfg = parse(bridge_toml("tcp/127.0.0.1:1"), "<t>", tmp_path)
    assert [r.id for r in cfg.robots] == list(range(N)) and cfg.scenario.n == N


@pytest.mark.integration
def test_graph_tokens_and_zero_twist_on_exit(tmp_path: Path) -> None:
    """The bridge shows in the ROS graph (node, MP and MS tokens, as ``ros2 topic list`` reads
    them), moves a commanded robot with TwistStamped, and on SIGINT leaves every robot's last
    command at zero. Every command's attachment carries the GID rmw_zenoh would derive from
    the publisher's MP token (computed here by the test robots' own wire code).

    The test's own session is the router, so it still hears the bridge's last puts.
    """
    import threading

    import zenoh

    from protocol import Command, Keys

    (tmp_path / "contract.toml").write_text(SCENARIO, encoding="utf-8")
    ep = endpoint(free_port())
    cfg = tmp_path / "bridge.toml"
    cfg.write_text(bridge_toml(ep, cmd_type="TwistStamped").replace('mode = "router"',
                                                                     'mode = "client"')
                   .replace("listen = ", "connect = "), encoding="utf-8")
    cond = threading.Condition()
    last: dict[str, tuple[float, float, float]] = {}
    gids: dict[str, set[bytes]] = {}
    moved: set[str] = set()

    def on_twist(sample: zenoh.Sample) -> None:
        robot = str(sample.key_expr).split("/")[1]
        twist = wire.decode_cmd(sample.payload.to_bytes(), wire.CMD_TYPES["TwistStamped"])
        att = sample.attachment.to_bytes() if sample.attachment is not None else b""
        with cond:
            last[robot] = twist
            gids.setdefault(robot, set()).add(att[17:])
            if any(twist):
                moved.add(robot)
            cond.notify_all()

    with zenoh.open(session_config("router", listen=[ep])) as router:
        sub = router.declare_subscriber(
            f"0/*/cmd_vel/geometry_msgs::msg::dds_::TwistStamped_/"
            f"{wire.HASHES[wire.CMD_TYPES['TwistStamped']]}", on_twist)
        with Proc([sys.executable, "-m", "tests.ros2_sim", str(cfg), "--connect", ep],
                  raw=True) as sim, \
             Proc(["bridge", "ros2", str(cfg), "--status-every", "0"]) as bridge:
            sim.wait_for(r"^READY ros2_sim n=8")
            bridge.wait_for(r"^READY bridge swarm=contract n=8 domain=0")
            tokens = [str(r.ok.key_expr) for r in router.liveliness().get("@ros2_lv/0/**",
                                                                          timeout=5.0)]
            mine = [t for t in tokens if "/tfa_bridge" in t]
            assert sum("/NN/" in t for t in mine) == 1, mine
            mp3 = [t for t in mine if "/MP/" in t and
                   "%r3%cmd_vel/geometry_msgs::msg::dds_::TwistStamped_/RIHS01_" in t]
            assert len(mp3) == 1, mine
            assert sum("/MS/" in t and "%r3%odom/nav_msgs::msg::dds_::Odometry_/" in t
                       for t in mine) == 1, mine
            keys = Keys("contract")
            told = False
            for seq in range(1, 200):  # a fresh command each round until r3 is told to move
                router.put(keys.cmd(3), Command(id=3, seq=seq, t=0.0, vel=(0.5, 0.0)).encode())
                with cond:
                    if cond.wait_for(lambda: "r3" in moved, timeout=0.05):
                        told = True
                        break
            assert told, "the bridge never sent r3 a moving TwistStamped"
            with cond:
                assert gids["r3"] == {wire.gid(mp3[0])}, (gids["r3"], mp3[0])
            assert bridge.stop() == 0, bridge.output
            assert "WARNING" not in bridge.output, bridge.output
            with cond:
                assert cond.wait_for(lambda: len(last) == 8 and not any(
                    any(t) for t in last.values()), timeout=5.0), last
            assert sim.stop() == 0, sim.output
        sub.undeclare()


@pytest.mark.integration
def test_cmd_type_mismatch_is_warned_once_per_robot(tmp_path: Path) -> None:
    """Robots subscribed to TwistStamped (a stock Jazzy TurtleBot3) behind a bridge that sends
    Twist: the bridge names each robot in one warning line, once, and still runs."""
    (tmp_path / "contract.toml").write_text(SCENARIO, encoding="utf-8")
    ep = endpoint(free_port())
    cfg = tmp_path / "bridge.toml"
    cfg.write_text(bridge_toml(ep, cmd_type="Twist"), encoding="utf-8")
    with Proc(["bridge", "ros2", str(cfg), "--status-every", "0"]) as bridge, \
         Proc([sys.executable, "-m", "tests.ros2_sim", str(cfg), "--connect", ep,
               "--cmd-type", "TwistStamped"], raw=True) as sim:
        sim.wait_for(r"^READY ros2_sim n=8")
        bridge.wait_for(r"^READY bridge swarm=contract n=8 domain=0")
        for i in range(N):
            bridge.wait_for(rf"^bridge: WARNING robot {i}: /ros2_sim subscribes to "
                            rf"/r{i}/cmd_vel as geometry_msgs/msg/TwistStamped .* but the "
                            rf"bridge sends geometry_msgs/msg/Twist .*cmd_type = \"TwistStamped\"")
        assert bridge.stop() == 0, bridge.output
        assert sim.stop() == 0, sim.output
    warnings = [ln for ln in bridge.output.splitlines() if "WARNING" in ln]
    assert sorted(warnings) == sorted(set(warnings)) and len(warnings) == N, warnings
    assert '"cmd_type_mismatch": 8' in bridge.output, bridge.output
