"""Bodies: the [body] section, start placement that keeps bodies apart, and the batch
simulator running the whole law (safety and settle) exactly as an agent would."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.distance import pdist

from agents.controller import Observation, decide
from protocol.errors import ConfigError
from world.batch import BatchSim, simulate
from world.metrics import obstacle_clearance
from world.scenario import load, parse

SAFE = ["body.radius=0.2", 'control.safety="barrier"', "control.safety_margin=0.05"]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_box_start_keeps_bodies_apart_and_off_obstacles(seed: int) -> None:
    scen = load("fig9b", ["body.radius=0.6", "swarm.box_size=[8.0, 8.0]",
                          "swarm.box_center=[36.0, 0.0]"])
    pos = BatchSim(scen, seed).positions
    assert pdist(pos).min() >= 1.2
    assert obstacle_clearance(pos, scen.geometry().obstacles).min() >= 0.6
    np.testing.assert_array_equal(pos, BatchSim(scen, seed).positions)


def test_points_start_is_the_plain_uniform_draw() -> None:
    scen = load("fig9b")
    rng = np.random.default_rng(5)
    expected = rng.uniform([-2.5, -2.5], [2.5, 2.5], size=(20, 2))
    np.testing.assert_array_equal(BatchSim(scen, 5).positions, expected)


def test_impossible_start_is_one_error_naming_the_scenario() -> None:
    scen = load("fig9b", ["body.radius=0.9", "swarm.box_size=[2.0, 2.0]"])
    with pytest.raises(ConfigError, match=r"fig9b\.toml: scenario 'fig9b' cannot place 20 "):
        BatchSim(scen, 0)


def test_listed_positions_that_overlap_are_refused() -> None:
    text = """
[scenario]
name = "t"
mode = "aggregate"
n = 3
duration = 1.0
dt = 0.1
[swarm]
sr = 20.0
d_u = 5.0
start = "positions"
box_size = [1.0, 1.0]
positions = [[0.0, 0.0], [0.9, 0.0], [0.0, 4.0]]
[body]
radius = 0.5
"""
    with pytest.raises(ConfigError, match=r"t\.toml: swarm\.positions: robot 1 is closer"):
        BatchSim(parse(text, "t.toml"), 0)
    BatchSim(parse(text.replace("0.9, 0.0", "1.0, 0.0"), "t.toml"), 0)  # touching is allowed


@pytest.mark.parametrize(("override", "needle"), [
    ("body.radius=-0.1", "body.radius must be >= 0.0"),
    ("body.radius=1.0", "body.radius must be < swarm.d_u / 2"),
    ('control.safety="cbf"', "control.safety must be one of 'off', 'barrier'"),
    ('control.arrival="park"', "control.arrival must be one of 'paper', 'settle'"),
    ("control.safety_margin=-1", "control.safety_margin must be >= 0.0"),
])
def test_bad_body_and_safety_values_name_file_and_key(override: str, needle: str) -> None:
    with pytest.raises(ConfigError) as err:
        load("fig9b", [override])
    text = str(err.value)
    assert text.startswith("world/scenario/shipped/fig9b.toml: ") and needle in text
    assert "\n" not in text


def test_safety_gain_must_keep_the_discrete_guarantee() -> None:
    with pytest.raises(ConfigError, match=r"control\.safety_gain times scenario\.dt"):
        load("fig9b", [*SAFE, "control.safety_gain=11"])


@pytest.mark.parametrize("arrival", ["paper", "settle"])
def test_batch_law_equals_each_agents_decide(arrival: str) -> None:
    """The batch simulator (pair from the cache + safety on the nearby robots, or full sets
    for settle) gives every robot exactly what decide gives on that robot's reply."""
    scen = load("fig9b", [*SAFE, f'control.arrival="{arrival}"'])
    sim = BatchSim(scen, 2)
    for tick in range(60):
        if tick % 20 == 0:
            dec = sim.decide_all()
            for i in range(sim.n):
                reply = sim.sense(i)
                obs = Observation(neighbours=reply.neighbours, obstacles=reply.obstacles,
                                  target=np.asarray(reply.target))
                np.testing.assert_allclose(dec.velocity[i], decide(obs, sim.params),
                                           rtol=0, atol=1e-12)
        sim.step()


def test_safe_fig10b_keeps_two_radii_through_the_run() -> None:
    """fig10b, radius 0.1·d_u, safety on (seed 7, not a seed any default was tuned on); its
    5×5 box cannot hold 10 bodies 2 apart by random draws, so it starts in a 10×10 box."""
    scen = load("fig10b", ["body.radius=1.0", 'control.safety="barrier"',
                           "control.safety_margin=0.1", "swarm.box_size=[10.0, 10.0]"])
    run = simulate(scen, 7)
    least = min(pdist(p).min() for p in run.positions)
    assert least >= 2.0
    assert obstacle_clearance(run.positions, scen.geometry().obstacles).min() >= 1.0
