"""Every recording of ``tfa sim``, ``spawn``, ``record`` and ``recover``, read by tools we did not
write: the ``pymcap-cli doctor`` validator and ``@mcap/core``, the official TypeScript reader
(``tests/foreign.py``). Also what they find there: log times since the Unix epoch, one sequence
per channel without gaps, and JSON world states and commands Foxglove can plot."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from deploy.cli import main
from deploy.recording.output import partial_path
from deploy.recording.simulation import DEFAULT_START_NS
from tests.foreign import doctor, ts_read
from tests.procs import Proc, free_port, start_agents, start_world, stop_all
from tests.swarm_helpers import Watch

DAY_NS = 86_400 * 10**9


def _python_view(path: Path) -> tuple[dict[str, list[int]], list[tuple[str, int, int, bytes]]]:
    """Per-topic sequences and (topic, log time, publish time, data) of every message."""
    seqs: dict[str, list[int]] = {}
    rows = []
    with open(path, "rb") as stream:
        for _s, ch, msg in make_reader(stream).iter_messages(log_time_order=False):
            seqs.setdefault(ch.topic, []).append(msg.sequence)
            rows.append((ch.topic, msg.log_time, msg.publish_time, msg.data))
    return seqs, rows


def _check_live_recording(path: Path, swarm: str, robots: int) -> dict:
    """Doctor and @mcap/core on a recording of live traffic; returns what @mcap/core read."""
    doctor(path)
    got = ts_read(path)
    assert all(g == 0 for g in got["gaps"].values()), got["gaps"]
    assert {f"tfa/{swarm}/world/state", "/world_state", "/commands", "/scene"} <= set(
        got["topics"]), got["topics"]
    assert got["json_ok"] == got["topics"]["/world_state"] + got["topics"]["/commands"]
    now = time.time_ns()
    assert now - DAY_NS < int(got["start"]) <= int(got["end"]) <= now  # epoch, the recorder's
    seqs, rows = _python_view(path)
    for topic, seq in seqs.items():
        assert sorted(seq) == list(range(len(seq))), topic  # per channel, from 0
    for topic, log_time, publish_time, _data in rows:
        assert abs(publish_time - log_time) < 10 * 10**9, topic  # Zenoh stamps: same epoch
    commands = [json.loads(d) for t, _l, _p, d in rows if t == "/commands"]
    assert {c["id"] for c in commands} == set(range(robots))
    assert all(isinstance(c["vx"], float) and isinstance(c["vy"], float) for c in commands)
    states = [json.loads(d) for t, _l, _p, d in rows if t == "/world_state"]
    assert {r["id"] for s in states for r in s["robots"]} == set(range(robots))
    return got


def test_sim_recording_passes_doctor_and_mcap_core(tmp_path: Path) -> None:
    out = tmp_path / "sim.mcap"
    assert main(["sim", "fig9b", "--seed", "8", "--duration", "30", "--quiet",
                 "--out", str(out)]) == 0
    summary = doctor(out)
    assert summary["messages"] == 3 * 301
    got = ts_read(out)
    assert got["topics"] == {"tfa/sim/world/state": 301, "/world_state": 301, "/scene": 301}
    assert got["gaps"] == {"tfa/sim/world/state": 0, "/world_state": 0, "/scene": 0}
    assert got["json_ok"] == 301
    assert (int(got["start"]), int(got["end"])) == (DEFAULT_START_NS,
                                                    DEFAULT_START_NS + 30 * 10**9)
    assert sorted(got["metadata"]) == ["run", "scenario"]
    assert sorted(got["schemas"]) == ["foxglove.SceneUpdate", "tfa.WorldState"]


def test_recovered_recording_passes_doctor_and_mcap_core(tmp_path: Path) -> None:
    full, cut, fixed = tmp_path / "full.mcap", tmp_path / "cut.mcap", tmp_path / "fixed.mcap"
    assert main(["sim", "fig9b", "--duration", "30", "--quiet", "--out", str(full)]) == 0
    data = full.read_bytes()
    cut.write_bytes(data[:len(data) // 2])  # what a crash leaves
    assert main(["recover", str(cut), str(fixed)]) == 0
    doctor(fixed)
    got = ts_read(fixed)
    assert 0 < got["topics"]["tfa/sim/world/state"] < 301
    assert all(g == 0 for g in got["gaps"].values())  # a prefix keeps its sequences
    assert int(got["start"]) == DEFAULT_START_NS


@pytest.mark.integration
def test_record_recording_passes_doctor_and_mcap_core(tmp_path: Path) -> None:
    out = tmp_path / "rec.mcap"
    world, ep = start_world("fig5", "fr", n=3)
    agents: list[Proc] = []
    try:
        agents = start_agents("fr", range(3), ep)
        for i, agent in enumerate(agents):
            agent.wait_for(rf"READY agent id={i}")
        with Proc(["record", "--out", str(out), "--swarm", "fr", "--connect", ep]) as rec:
            rec.wait_for(rf"READY record out={out} partial={partial_path(out)}")
            with Watch("client", ep) as watch:
                watch.follow("tfa/fr")
                watch.wait(lambda: len(watch.states) >= 20, 30, "20 world states")
            assert rec.stop() == 0, rec.output
    finally:
        codes = stop_all(agents)
        world_code = world.stop()
    assert codes == [0, 0, 0] and world_code == 0
    assert not partial_path(out).exists()
    _check_live_recording(out, "fr", 3)


@pytest.mark.integration
def test_spawn_recording_passes_doctor_and_mcap_core(tmp_path: Path) -> None:
    out = tmp_path / "spawn.mcap"
    with Proc(["spawn", "fig5", "--n", "3", "--duration", "6", "--record", str(out),
               "--port", str(free_port())]) as spawn:
        spawn.wait_for(r"READY spawn n=3", timeout=90)
        assert spawn.wait(90) == 0, spawn.output
    _check_live_recording(out, "default", 3)
