"""The batch simulator applies [sensor] as the world does, refuses what it cannot apply, and its
process twin (``batch.timing = "processes"``) keeps the agents' clocks, hold and watchdog."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from agents.controller import decide
from agents.process import observation_of
from agents.timing import Schedule
from protocol.errors import ConfigError
from protocol.messages import SenseRequest
from world.batch import BatchSim, simulate
from world.core import WorldCore
from world.ensemble import simulate_many
from world.sensed import sensed_velocities, sensor_rng
from world.sensing import SpatialIndex
from world.sensor_model import SensorModel
from world.twin import TwinSim

from world.scenario import load  # isort: skip

REPO = Path(__file__).resolve().parent.parent


def test_sensed_path_with_an_ideal_sensor_is_the_vectorised_law() -> None:
    sim = BatchSim(load("fig6"), seed=4)
    rows = np.arange(sim.n)
    exact = sim._decide_rows(rows)[0].velocity
    got = sensed_velocities(SpatialIndex(sim.positions), rows, sim.sr, sim.obstacles,
                            sim.target, SensorModel(), sensor_rng(4), [sim.params] * sim.n)
    np.testing.assert_array_equal(got, exact)


def test_batch_senses_through_the_worlds_sensor_stream() -> None:
    """The same noisy replies as WorldCore.handle_sense for the same seed and query order."""
    scen = load("fig6", ["sensor.noise_std=0.3", "sensor.dropout=0.2",
                         "sensor.compass_bias_deg=7.0"])
    world, sim = WorldCore(scen, "default", 9), BatchSim(scen, 9)
    np.testing.assert_array_equal(world.pos, sim.positions)
    want = []
    for i in range(scen.n):
        req = SenseRequest(id=i, seq=1, t=0.0).encode()
        want.append(decide(observation_of(world.handle_sense(f"tfa/default/sense/{i}", req)[1]),
                           sim.params))
    got = sim._law(np.arange(scen.n))
    np.testing.assert_array_equal(got, np.stack(want))


def test_noise_changes_a_sim_run_and_the_seed_fixes_it() -> None:
    clean = simulate(load("fig5"), 1, duration=5.0).positions
    noisy = [simulate(load("fig5", ["sensor.noise_std=0.5"]), 1, duration=5.0).positions
             for _ in range(2)]
    assert noisy[0].tobytes() == noisy[1].tobytes()
    assert not np.array_equal(clean, noisy[0])
    many = simulate_many(load("fig5", ["sensor.noise_std=0.5"]), [1, 2], duration=5.0)
    np.testing.assert_array_equal(many.positions[0], noisy[0])


@pytest.mark.parametrize(("overrides", "key"), [
    (["runtime.jitter=0.2"], "runtime.jitter"),
    (["batch.delay=0.05"], "batch.delay"),
    (["batch.timing='processes'", "batch.update_fraction=0.5"], "batch.update_fraction"),
    (["runtime.dead_body='remove'"], "runtime.dead_body"),
])
def test_tfa_sim_refuses_keys_it_cannot_apply(overrides: list[str], key: str,
                                              tmp_path: Path) -> None:
    sets = [a for o in overrides for a in ("--set", o)]
    proc = subprocess.run([sys.executable, "-m", "deploy.cli", "sim", "fig5", *sets, "--out",
                           str(tmp_path / "x.mcap")], capture_output=True, text=True, cwd=REPO,
                          timeout=60)
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.count("\n") == 1 and key in proc.stderr
    assert "the batch simulator" in proc.stderr and not (tmp_path / "x.mcap").exists()


def test_world_refuses_batch_keys() -> None:
    with pytest.raises(ConfigError, match=r"batch\.update_fraction = 0\.5 .*Zenoh world"):
        WorldCore(load("fig5", ["batch.update_fraction=0.5"]), "default", 0)


def test_twin_runs_each_robot_on_its_agents_schedule() -> None:
    scen = load("fig6", ["batch.timing='processes'"])
    sim = TwinSim(scen, 3)
    for i, sched in enumerate(sim.schedules):
        agent = Schedule.draw(10.0, 0.1, 0.1, 3, i, 0.0)
        assert (sched.rate_hz, sched.phase) == (agent.rate_hz, agent.phase)
        assert sim.robot_params[i].period == agent.period
    for _ in range(100):  # 10 s
        sim.step()
    rates = np.array([s.rate_hz for s in sim.schedules])
    assert abs(sim.decisions - rates.sum() * 10.0) <= scen.n  # one tick per period, none lost
    assert sim.skipped == 0
    a = simulate(scen, 3, duration=10.0)
    b = simulate(scen, 3, duration=10.0)
    assert a.positions.tobytes() == b.positions.tobytes()
    np.testing.assert_array_equal(a.positions[-1], sim.positions)
    sync = simulate(load("fig6"), 3, duration=10.0)
    assert not np.array_equal(sync.positions, a.positions)


def test_twin_holds_the_last_command_until_the_watchdog() -> None:
    """At 1 Hz with a 0.35 s watchdog a command moves its robot for 3 or 4 ticks of 0.1 s."""
    scen = load("fig5", ["batch.timing='processes'", "runtime.agent_rate_hz=1.0",
                         "runtime.rate_spread=0.0", "runtime.jitter=0.0",
                         "runtime.watchdog=0.35"])
    run = simulate(scen, 2, duration=6.0)
    moving = np.hypot(*np.moveaxis(run.velocities, -1, 0)) > 0     # (T, n)
    held = np.diff(run.velocities, axis=0)
    for i in range(scen.n):
        spans = np.diff(np.flatnonzero(np.diff(np.r_[0, moving[:, i], 0])))[::2]
        spans = spans[:-1] if moving[-1, i] else spans  # the last one is cut by the run's end
        assert len(spans) >= 4 and set(spans.tolist()) <= {3, 4}
        changed = np.flatnonzero(np.abs(held[:, i]).max(axis=1) > 0)
        assert len(changed) <= 2 * 7  # the command changes only when a new one arrives or stops


def test_twin_delay_arrives_late_and_skips_ticks_beyond_a_period() -> None:
    base = ["batch.timing='processes'", "runtime.rate_spread=0.0", "runtime.jitter=0.0"]
    late = TwinSim(load("fig5", [*base, "batch.delay=0.25"]), 1)
    for _ in range(30):
        late.step()
    # 3 s of ticks that each take 0.25 s: about 12 per robot, the others skipped.
    assert late.skipped > 0 and abs(late.decisions - 12 * late.n) <= late.n
    first = np.flatnonzero(np.hypot(*late.velocities.T) > 0)
    assert len(first)  # commands do arrive
    fresh = TwinSim(load("fig5", [*base, "batch.delay=0.25"]), 1)
    fresh.step()
    fresh.step()
    assert not np.hypot(*fresh.velocities.T).any()  # no command has arrived in 0.2 s
