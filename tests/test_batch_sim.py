"""world.batch: start positions, physics tick, asynchrony, determinism, recording, errors."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from protocol.errors import ConfigError, SimulationError
from protocol.messages import WorldState
from world.batch import BatchSim, simulate
from world.runners import tick_count
from world.scenario import load


def test_box_start_is_uniform_in_the_box_and_seeded() -> None:
    # Points (flock20's bodies could not fit 500 in this box; tests/test_bodies.py has those).
    scen = load("flock20", ["swarm.box_center=[5.0, -3.0]", "swarm.box_size=[4.0, 2.0]",
                            "body.radius=0.0"])
    a = BatchSim(scen, seed=3, n=500)
    assert a.positions.shape == (500, 2)
    assert np.all(np.abs(a.positions - [5.0, -3.0]) <= [2.0, 1.0])
    np.testing.assert_array_equal(a.ids, np.arange(500))
    np.testing.assert_array_equal(a.positions, BatchSim(scen, seed=3, n=500).positions)
    assert not np.array_equal(a.positions, BatchSim(scen, seed=4, n=500).positions)


def test_explicit_start_positions_and_n_mismatch() -> None:
    scen = load("fig3a")
    sim = BatchSim(scen, seed=0)
    np.testing.assert_array_equal(sim.positions, np.array(scen.swarm.positions))
    with pytest.raises(ConfigError, match="n cannot be 4"):
        BatchSim(scen, seed=0, n=4)
    with pytest.raises(ConfigError, match="positive integer"):
        BatchSim(load("flock20"), seed=0, n=0)


def test_external_velocities_are_clamped_and_held_for_one_tick() -> None:
    scen = load("flock20")  # v_max = 2, dt = 0.05
    sim = BatchSim(scen, seed=0, n=3)
    start = sim.positions.copy()
    sim.step(np.array([[1.0, 0.0], [30.0, 40.0], [0.0, 0.0]]))
    np.testing.assert_allclose(sim.velocities, [[1.0, 0.0], [1.2, 1.6], [0.0, 0.0]])
    np.testing.assert_allclose(sim.positions - start, sim.velocities * 0.05)
    assert sim.tick == 1 and sim.t == pytest.approx(0.05)


def test_bad_commands_and_non_finite_positions_raise() -> None:
    sim = BatchSim(load("flock20"), seed=0, n=3)
    with pytest.raises(SimulationError, match="non-finite velocity"):
        sim.step(np.array([[np.nan, 0.0], [0.0, 0.0], [0.0, 0.0]]))
    with pytest.raises(SimulationError, match="shape"):
        sim.step(np.zeros((2, 2)))
    sim.positions[1] = [np.inf, 0.0]
    with pytest.raises(SimulationError, match="robot 1"):
        sim.step(np.zeros((3, 2)))


def test_law_step_applies_decide_all() -> None:
    sim = BatchSim(load("fig6"), seed=5)
    expected = sim.decide_all().velocity
    before = sim.positions.copy()
    sim.step()
    np.testing.assert_array_equal(sim.velocities, expected)
    np.testing.assert_array_equal(sim.positions, before + expected * sim.dt)
    assert np.all(np.hypot(*sim.velocities.T) <= sim.v_max * (1 + 1e-12))


def test_update_fraction_redecides_only_a_seeded_subset() -> None:
    scen = load("fig6", ["batch.update_fraction=0.5"])
    sim = BatchSim(scen, seed=1, n=200)
    for _ in range(3):
        sim.step()
    rng = copy.deepcopy(sim.rng)
    chosen = rng.random(sim.n) < 0.5
    old = sim.velocities.copy()
    new = sim.decide_all().velocity
    sim.step()
    assert 50 < chosen.sum() < 150
    np.testing.assert_array_equal(sim.velocities[chosen], new[chosen])
    np.testing.assert_array_equal(sim.velocities[~chosen], old[~chosen])
    assert not np.array_equal(old[chosen], new[chosen])


def test_state_is_a_valid_world_state() -> None:
    sim = BatchSim(load("flock20"), seed=0)
    sim.step()
    st = WorldState.decode(sim.state().encode(), WorldState.MAX_BYTES)
    assert st.tick == 1 and st.t == pytest.approx(sim.dt)
    np.testing.assert_array_equal(st.pos, sim.positions)
    np.testing.assert_array_equal(st.vel, sim.velocities)
    assert st.alive.all() and list(st.ids) == list(range(sim.n))


def test_simulate_records_every_kth_tick_and_the_last() -> None:
    scen = load("fig5")
    seen: list[WorldState] = []
    run = simulate(scen, 2, duration=1.05, record_every=4, on_state=seen.append)
    ticks = tick_count(scen, 1.05)
    expected = [0, *range(4, ticks + 1, 4)]
    if expected[-1] != ticks:
        expected.append(ticks)
    assert [s.tick for s in seen] == expected
    assert run.positions.shape == (len(expected), scen.n, 2)
    np.testing.assert_allclose(run.times, np.array(expected) * scen.scenario.dt)
    np.testing.assert_array_equal(run.positions[-1], seen[-1].pos)
    short = simulate(scen, 2, duration=1.05, record_every=4, keep_history=False)
    np.testing.assert_array_equal(short.positions[0], run.positions[-1])


@pytest.mark.parametrize("name", ["fig6", "fig9b"])
def test_same_seed_same_run_bit_for_bit(name: str) -> None:
    scen = load(name, ["batch.update_fraction=0.7"])
    a = simulate(scen, 11, duration=3.0)
    b = simulate(scen, 11, duration=3.0)
    c = simulate(scen, 12, duration=3.0)
    assert a.positions.tobytes() == b.positions.tobytes()
    assert a.velocities.tobytes() == b.velocities.tobytes()
    assert not np.array_equal(a.positions, c.positions)


def test_bad_run_arguments() -> None:
    scen = load("fig5")
    with pytest.raises(ConfigError, match="duration"):
        simulate(scen, 0, duration=-1.0)
    with pytest.raises(ConfigError, match="duration"):
        simulate(scen, 0, duration=float("nan"))
    with pytest.raises(ConfigError, match="record_every"):
        simulate(scen, 0, record_every=0)


def test_sense_follows_positions_edited_in_place() -> None:
    sim = BatchSim(load("fig4"), seed=0)  # a 5 x 5 box, SR = 20: everyone senses everyone
    before = sim.sense(0).neighbours.copy()
    sim.positions[1] += [0.5, -0.25]
    after = sim.sense(0).neighbours
    np.testing.assert_allclose(after, sim.positions[1:] - sim.positions[0])
    assert not np.array_equal(before, after)
