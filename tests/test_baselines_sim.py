"""The baselines in the batch simulator and the world: their own runs, on what a robot senses.

* On fig6 Olfati-Saber settles to a quasi-lattice; every law reaches the flock20 target.
* A baseline's run is its own: it differs from TFA's, and it is exactly an independent loop
  that calls the baseline's ``decide_batch`` on every robot within SR with the velocities.
* The batch simulator gives a baseline what the world's version-2 sense reply gives.
"""

from __future__ import annotations

import numpy as np
import pytest

from agents.laws import LAW_NAMES, LAWS
from protocol.messages import SenseRequest
from world import lattice
from world.batch import BatchSim, simulate
from world.core import WorldCore
from world.ensemble import simulate_many
from world.scenario import load
from world.sensing import SpatialIndex, candidates, nearby, obstacle_points


def _law(name: str, law: str, *extra: str):
    return load(name, [f'control.law="{law}"', *extra])


@pytest.mark.parametrize("seed", range(5))
def test_olfati_saber_settles_fig6_to_a_quasi_lattice(seed: int) -> None:
    scen = _law("fig6", "olfati_saber")
    final = simulate(scen, seed).positions[-1]
    pairs = lattice.lattice_distances(final, scen.swarm.d_u)
    assert pairs.size >= 3
    assert lattice.lattice_fraction(final, scen.swarm.d_u) >= 0.8


@pytest.mark.parametrize("law", LAW_NAMES)
def test_every_law_reaches_the_flock20_target(law: str) -> None:
    scen = _law("flock20", law)
    geo = scen.geometry()
    assert geo.target is not None and geo.reach_radius is not None
    for seed in (0, 1):
        final = simulate(scen, seed).positions[-1]
        assert np.hypot(*(final.mean(axis=0) - geo.target)) <= geo.reach_radius, (law, seed)


def _independent(scen, seed: int, ticks: int) -> np.ndarray:
    """The baseline law run by hand: all robots within SR, velocities from the last tick."""
    sim = BatchSim(scen, seed)
    ctl = scen.controller()
    pos, vel = sim.positions.copy(), np.zeros_like(sim.positions)
    n = len(pos)
    rows = np.arange(n)
    idx = np.tile(rows, (n, 1))
    obs, obs_ok = obstacle_points(pos, sim.obstacles, sim.sr)
    for _ in range(ticks):
        found = candidates(pos, rows, idx, sim.sr)
        rel = np.where(found.valid[..., None], vel[idx] - vel[:, None, :], 0.0)
        obs, obs_ok = obstacle_points(pos, sim.obstacles, sim.sr)
        tgt = None if sim.target is None else sim.target[None] - pos
        vel = LAWS[scen.control.law].decide_batch(found.rel, found.valid, obs, obs_ok, tgt,
                                                 ctl.params, velocity=vel,
                                                 neighbour_velocities=rel,
                                                 gains=ctl.gains).velocity
        pos = pos + vel * sim.dt
    return pos


@pytest.mark.parametrize("law", ["olfati_saber", "reynolds"])
def test_a_baseline_run_is_its_own_law_not_tfa(law: str) -> None:
    scen = _law("flock20", law, "scenario.duration=10.0")
    run = simulate(scen, 3)
    tfa = simulate(load("flock20", ["scenario.duration=10.0"]), 3)
    assert np.array_equal(run.positions[0], tfa.positions[0])   # the same start
    assert not np.allclose(run.positions[-1], tfa.positions[-1], atol=0.5)
    ticks = len(run.times) - 1
    assert np.allclose(run.positions[-1], _independent(scen, 3, ticks), atol=1e-9)
    again = simulate(scen, 3)
    assert np.array_equal(run.positions, again.positions)       # same seed, same bytes
    ens = simulate_many(scen, [3, 4])
    assert not ens.looped and np.array_equal(ens.positions[0], run.positions)


def test_the_batch_senses_what_the_world_replies_with_velocities() -> None:
    scen = _law("flock20", "olfati_saber", "scenario.n=12", "swarm.box_size=[16.0, 16.0]")
    world = WorldCore(scen, "b", seed=2)
    rng = np.random.default_rng(0)
    world.vel = rng.normal(0, 1, world.vel.shape)
    index, found = nearby(world.pos, np.arange(world.n), scen.swarm.sr, scen.swarm.sr)
    for i in range(world.n):
        ok = found.valid[i]
        assert np.array_equal(index[i][ok], SpatialIndex(world.pos).within(i, scen.swarm.sr))
        req = SenseRequest(id=i, seq=1, t=0.0, velocities=True)
        _, reply = world.handle_sense(f"tfa/b/sense/{i}", req.encode())
        assert reply.version() == 2
        assert np.array_equal(reply.neighbours, found.rel[i][ok])
        assert reply.velocity == tuple(world.vel[i])
        assert np.array_equal(reply.neighbour_velocities, world.vel[index[i][ok]] - world.vel[i])
        _, old = world.handle_sense(f"tfa/b/sense/{i}", SenseRequest(id=i, seq=2, t=0.0).encode())
        assert old.version() == 1 and old.velocity is None and old.neighbour_velocities is None
        assert np.array_equal(old.neighbours, reply.neighbours)
