"""The batch simulator's two paths (batch.kernel): the compiled law writes the very bytes of the
numpy law on every figure scenario, the choice is visible, and a law the kernel lacks falls back.

Every shipped scenario of the paper's law runs in full on both paths and the states (every
position and velocity, which are all a recording's messages are made of) are compared bit for
bit; four of them also go through ``tfa sim`` and every message of both MCAP files is hashed
(all twelve pass that too, in about three minutes: parametrize it over ``FIGURES``).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

import world.kernel
from deploy.cli import main
from protocol.errors import ConfigError
from world.batch import BatchSim, simulate
from world.scenario import load

#: The shipped scenarios that run the paper's law (flock20 adds bodies, the barrier safety and
#: settle, which the kernel lacks: see the last test).
FIGURES = ["fig3a", "fig3b", "fig3c", "fig3d", "fig4", "fig5", "fig6", "fig7", "fig9a", "fig9b",
           "fig10a", "fig10b"]


def message_hash(path: Path) -> tuple[str, int]:
    """SHA-256 over every message of every channel (topic, log time, bytes), and the count."""
    digest, count = hashlib.sha256(), 0
    with path.open("rb") as stream:
        for _schema, channel, message in make_reader(stream).iter_messages(log_time_order=True):
            digest.update(channel.topic.encode() + message.log_time.to_bytes(8, "little"))
            digest.update(message.data)
            count += 1
    return digest.hexdigest(), count


@pytest.mark.parametrize("name", FIGURES)
def test_every_figure_scenario_is_the_same_run_on_both_paths(name: str) -> None:
    runs = [simulate(load(name, [f"batch.kernel={k}"]), 3) for k in ("numpy", "compiled")]
    assert runs[0].positions.shape[0] > 100
    np.testing.assert_array_equal(runs[0].positions, runs[1].positions)
    np.testing.assert_array_equal(runs[0].velocities, runs[1].velocities)


@pytest.mark.parametrize("name", ["fig3a", "fig6", "fig9b", "fig10b"])
def test_tfa_sim_writes_the_same_messages_on_both_paths(tmp_path: Path, name: str) -> None:
    """The files' bytes over 20 s of each figure (the whole runs are compared above)."""
    hashes = {}
    for kernel in ("numpy", "compiled"):
        out = tmp_path / f"{kernel}.mcap"
        assert main(["sim", name, "--seed", "3", "--quiet", "--duration", "20", "--set",
                     f"batch.kernel={kernel}", "--out", str(out)]) == 0
        hashes[kernel] = message_hash(out)
    assert hashes["numpy"][1] > 100
    assert hashes["numpy"] == hashes["compiled"]


def test_asynchronous_updates_are_the_same_run_on_both_paths() -> None:
    runs = [simulate(load("fig9b", [f"batch.kernel={k}", "batch.update_fraction=0.4"]), 5,
                     duration=20.0) for k in ("numpy", "compiled")]
    np.testing.assert_array_equal(runs[0].positions, runs[1].positions)
    np.testing.assert_array_equal(runs[0].velocities, runs[1].velocities)


def test_a_large_flock_is_the_same_run_on_both_paths() -> None:
    sets = ["swarm.box_size=[120.0, 120.0]"]
    runs = [simulate(load("fig9b", [*sets, f"batch.kernel={k}"]), 2, n=1500, duration=1.5)
            for k in ("numpy", "compiled")]
    np.testing.assert_array_equal(runs[0].positions, runs[1].positions)


def test_the_choice_is_visible_and_the_key_is_checked() -> None:
    assert BatchSim(load("fig5"), 0).kernel == "compiled"  # auto, a law the kernel has
    assert BatchSim(load("fig5", ["batch.kernel=numpy"]), 0).kernel == "numpy"
    with pytest.raises(ConfigError, match="kernel"):
        load("fig5", ["batch.kernel=fast"])
    sim = BatchSim(load("fig5", ["batch.kernel=compiled"]), 0)
    decision = sim.decide_all()
    want = BatchSim(load("fig5", ["batch.kernel=numpy"]), 0).decide_all()
    np.testing.assert_array_equal(decision.velocity, want.velocity)
    np.testing.assert_array_equal(decision.i1, want.i1)
    np.testing.assert_array_equal(decision.i2, want.i2)


def test_a_law_the_kernel_lacks_runs_on_numpy_or_is_refused(
        monkeypatch: pytest.MonkeyPatch) -> None:
    # As if Params.speed_model were a law option the kernel did not implement.
    monkeypatch.setattr(world.kernel, "KNOWN", world.kernel.KNOWN - {"speed_model"})
    sets = ["control.speed_model=proportional"]
    sim = BatchSim(load("fig5", sets), 0)
    assert sim.kernel == "numpy" and "speed_model" in sim.kernel_note
    with pytest.raises(ConfigError, match=r"compiled.*speed_model"):
        BatchSim(load("fig5", [*sets, "batch.kernel=compiled"]), 0)


def test_flock20s_safety_and_settle_run_on_numpy() -> None:
    sim = BatchSim(load("flock20"), 0)
    assert sim.kernel == "numpy" and "Params." in sim.kernel_note
    with pytest.raises(ConfigError, match="compiled"):
        BatchSim(load("flock20", ["batch.kernel=compiled"]), 0)


@pytest.mark.parametrize("sets", [['control.law="olfati_saber"'], ["sensor.noise_std=0.1"],
                                  ['batch.timing="processes"']])
def test_runs_the_kernel_does_not_compute_take_numpy_or_are_refused(sets: list[str]) -> None:
    # A baseline law, a sensor model and the process twin are not the kernel's vectorised TFA.
    sim = BatchSim(load("fig5", sets), 0)
    assert sim.kernel == "numpy" and sim.kernel_note
    with pytest.raises(ConfigError, match="compiled"):
        BatchSim(load("fig5", [*sets, "batch.kernel=compiled"]), 0)
