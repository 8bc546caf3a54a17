"""Runs the world contract (``tests/world_contract.py``) against every world we have.

1. ``zenoh``: a real ``tfa world`` process on a free loopback port, through ``ZenohPort`` (a
   real Zenoh client session).
2. ``batch``: ``world.batch.BatchSim`` in-process, through ``BatchPort`` below.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from deploy.zenoh.config import session_config
from protocol import Command, ProtocolError, SenseReply, SenseRequest, WorldInfo, WorldState
from tests import world_contract as contract
from tests.procs import start_world
from world.batch import BatchSim
from world.scenario import Scenario, parse

SEED = 7
#: Robots spread wider than SR (some pairs out of range), one obstacle among them, a target.
SCENARIO = """
[scenario]
name = "contract"
mode = "flock"
n = 8
duration = 10.0
dt = 0.02
seed = 7

[swarm]
sr = 10.0
d_u = 4.0
box_size = [24.0, 24.0]

[control]
v_max = 2.0

[target]
position = [50.0, 0.0]

[[obstacles]]
center = [0.0, 0.0]
radius = 1.5

[runtime]
state_rate_hz = 50.0
watchdog = 1.0
"""


class BatchPort:
    """A ``WorldPort`` over the batch simulator: commands are held until replaced."""

    tolerance = 1e-9
    not_applicable = {  # noqa: RUF012
        "check_watchdog_stops_body": "the batch simulator has no clock: a command is held "
                                     "until the next one, by design",
    }

    def __init__(self, scenario: Scenario, seed: int) -> None:
        self.sim = BatchSim(scenario, seed)
        self.cmd = np.zeros((self.sim.n, 2))
        geometry = scenario.geometry()
        target = None if geometry.target is None else tuple(geometry.target.tolist())
        self._info = WorldInfo(swarm="batch", scenario=scenario.to_toml(), sr=self.sim.sr,
                               tick=self.sim.dt, speed_limit=self.sim.v_max,
                               ids=tuple(range(self.sim.n)), obstacles=geometry.obstacles,
                               target=target)

    def info(self) -> WorldInfo:
        return self._info

    def sense(self, req: SenseRequest) -> SenseReply:
        if not 0 <= req.id < self.sim.n:
            raise ProtocolError("unknown-robot", f"robot {req.id} is not simulated")
        return dataclasses.replace(self.sim.sense(req.id, velocities=req.velocities),
                                   seq=req.seq)

    def command(self, cmd: Command) -> None:
        if 0 <= cmd.id < self.sim.n:
            self.cmd[cmd.id] = cmd.vel

    def advance(self, seconds: float) -> WorldState:
        for _ in range(max(1, math.ceil(seconds / self.sim.dt - 1e-9))):
            self.sim.step(self.cmd)
        return self.sim.state()


@pytest.fixture(scope="module")
def scenario_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("contract") / "contract.toml"
    path.write_text(SCENARIO, encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def zenoh_port(scenario_file: Path) -> Iterator[contract.ZenohPort]:
    world, ep = start_world(scenario_file, "contract", ready=r"^READY world swarm=contract n=8 ")
    with world:
        with contract.ZenohPort(session_config("client", connect=[ep]), "contract") as port:
            yield port
        code = world.stop()
        assert code == 0, world.output
        assert "FINAL world stats=" in world.output


@pytest.fixture(scope="module")
def batch_port() -> BatchPort:
    return BatchPort(parse(SCENARIO, "<contract>"), SEED)


@pytest.fixture(params=["zenoh", "batch"])
def port(request: pytest.FixtureRequest) -> contract.WorldPort:
    return request.getfixturevalue(f"{request.param}_port")


@pytest.mark.integration
@pytest.mark.parametrize("check", list(contract.CHECKS))
def test_contract(port: contract.WorldPort, check: str) -> None:
    if check in port.not_applicable:
        pytest.skip(f"not applicable: {port.not_applicable[check]}")
    result = contract.CHECKS[check](port)
    if check == "check_sense_matches_ground_truth":
        assert isinstance(result, dict)
        assert result["sensed"] > 0 and result["beyond"] > 0 and result["obstacles"] > 0, result
