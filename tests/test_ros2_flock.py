"""A flocking run through ``tfa bridge ros2``: unchanged ``tfa agent`` processes drive five
simulated unicycles (``tests.ros2_sim``, Odometry out, Twist in over rmw_zenoh keys) past a disc
obstacle to the target.

Passes when the swarm's centroid reaches ``target.reach_radius`` of the target, every state on
the way shows every robot outside the obstacle disc, and every process exits 0 on SIGINT.
"""

from __future__ import annotations

import sys
from contextlib import ExitStack
from pathlib import Path

import numpy as np
import pytest

from tests.procs import Proc, endpoint, free_port, start_agents
from tests.swarm_helpers import Watch

N = 5
SCENARIO = """
[scenario]
name = "bridge_flock"
mode = "flock"
n = 5
duration = 40.0
dt = 0.05
seed = 3

[swarm]
sr = 20.0
d_u = 4.0
start = "box"
box_center = [0.0, 0.0]
box_size = [8.0, 8.0]

[control]
speed_model = "constant"
v_max = 2.0
gain = 1.0
margin = 2.0

[target]
position = [40.0, 0.0]
reach_radius = 10.0

[[obstacles]]
center = [20.0, 2.0]
radius = 2.0

[runtime]
agent_rate_hz = 10.0
rate_spread = 0.1
jitter = 0.1
state_rate_hz = 10.0
watchdog = 0.5
dead_body = "stay"
"""
TARGET, OBSTACLE, RADIUS, REACH = np.array([40.0, 0.0]), np.array([20.0, 2.0]), 2.0, 10.0


def config(listen: str) -> str:
    lines = ['[bridge]', 'swarm = "flock"', 'scenario = "flock.toml"', 'stale_after = 0.5', '',
             '[zenoh]', 'mode = "router"', f'listen = ["{listen}"]', '',
             '[drive]', 'max_linear = 2.2', 'max_angular = 4.0', 'k_turn = 6.0',
             'align_angle = 0.3', '']
    for i in range(N):
        lines += ['[[robots]]', f'id = {i}', f'pose_topic = "/tb{i}/odom"',
                  'pose_type = "Odometry"', f'cmd_topic = "/tb{i}/cmd_vel"',
                  'drive = "unicycle"', '']
    return "\n".join(lines)


@pytest.mark.integration
def test_flock_through_bridge_reaches_target_without_penetration(tmp_path: Path) -> None:
    (tmp_path / "flock.toml").write_text(SCENARIO, encoding="utf-8")
    ep = endpoint(free_port())
    cfg = tmp_path / "bridge.toml"
    cfg.write_text(config(ep), encoding="utf-8")
    with ExitStack() as stack:
        bridge = stack.enter_context(Proc(["bridge", "ros2", str(cfg), "--status-every", "0"]))
        sim = stack.enter_context(Proc([sys.executable, "-m", "tests.ros2_sim", str(cfg),
                                        "--connect", ep], raw=True))
        sim.wait_for(r"^READY ros2_sim n=5")
        bridge.wait_for(r"^READY bridge swarm=flock n=5 domain=0")
        watch = stack.enter_context(Watch("client", ep)).follow("tfa/flock")
        agents = [stack.enter_context(a)
                  for a in start_agents("flock", range(N), ep, "--seed", "3")]
        for i, agent in enumerate(agents):
            agent.wait_for(rf"^READY agent id={i}")

        def arrived() -> bool:
            return bool(watch.states) and np.hypot(
                *(watch.states[-1].pos.mean(axis=0) - TARGET)) <= REACH
        watch.wait(arrived, timeout=60.0, what="the swarm's centroid to reach the target")
        with watch.cond:
            states = list(watch.states)
        for agent in agents:
            assert agent.stop() == 0, agent.output
        assert sim.stop() == 0, sim.output
        code = bridge.stop()
        assert code == 0, bridge.output
    pos = np.stack([s.pos for s in states])  # (k, n, 2)
    clearance = np.hypot(*(pos - OBSTACLE).transpose(2, 0, 1)) - RADIUS
    assert clearance.min() > 0, f"a robot entered the obstacle: clearance {clearance.min():.3f}"
    assert pos[:, :, 0].max() > OBSTACLE[0] + RADIUS, "the swarm never passed the obstacle"
    assert "FINAL bridge stats=" in bridge.output
    print(f"bridge flock: arrived at t={states[-1].t:.1f}s, min obstacle clearance "
          f"{clearance.min():.2f}, {len(states)} states")
