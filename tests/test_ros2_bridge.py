"""The world contract against ``tfa bridge ros2`` driving simulated unicycles over rmw_zenoh.

Real processes: the bridge (a Zenoh router on a free loopback port), ``tests.ros2_sim`` (eight
kinematic unicycles publishing Odometry and taking Twist on rmw_zenoh keys), and the contract's
``ZenohPort`` client. The contract scenario is ``tests.test_world_contract.SCENARIO``.

Tolerance: the bridge samples real(istic) poses, published every 10 ms by another process, so a
position in a state is up to one pose period plus transport latency old; the port's tolerance is
``TOLERANCE`` units (robots move at most 2 units/s), not the simulators' 1e-9.
"""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from deploy.zenoh_config import session_config
from tests import world_contract as contract
from tests.procs import Proc, endpoint, free_port
from tests.test_world_contract import SCENARIO

TOLERANCE = 0.06
N = 8


def bridge_toml(listen: str, drive: str = "unicycle", pose_type: str = "Odometry") -> str:
    lines = ['[bridge]', 'swarm = "contract"', 'scenario = "contract.toml"',
             'stale_after = 0.5', 'pose_wait = 30.0', '',
             '[zenoh]', 'mode = "router"', f'listen = ["{listen}"]', '',
             '[drive]', 'max_linear = 2.5', 'max_angular = 6.0', 'k_turn = 8.0',
             'align_angle = 0.1', '']
    for i in range(N):
        lines += ['[[robots]]', f'id = {i}', f'pose_topic = "/r{i}/odom"',
                  f'pose_type = "{pose_type}"', f'cmd_topic = "/r{i}/cmd_vel"',
                  f'drive = "{drive}"', '']
    return "\n".join(lines)


@pytest.fixture(scope="module")
def bridge_port(tmp_path_factory: pytest.TempPathFactory) -> Iterator[contract.ZenohPort]:
    folder = tmp_path_factory.mktemp("ros2")
    (folder / "contract.toml").write_text(SCENARIO, encoding="utf-8")
    ep = endpoint(free_port())
    config = folder / "bridge.toml"
    config.write_text(bridge_toml(ep), encoding="utf-8")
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
