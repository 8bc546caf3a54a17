"""A real ``tfa record`` SIGKILLed in a running swarm loses at most 1 s once recovered."""

from __future__ import annotations

import signal
from pathlib import Path

import pytest

from deploy.cli import main
from deploy.recording.mcap_io import iter_messages, read_metadata
from deploy.recording.output import partial_path
from protocol.messages import WorldState
from tests.procs import Proc, start_agents, start_world
from tests.swarm_helpers import Watch


@pytest.mark.integration
def test_sigkilled_tfa_record_loses_at_most_one_second(tmp_path: Path) -> None:
    crash, fixed = tmp_path / "crash.mcap", tmp_path / "fixed.mcap"
    world, ep = start_world("fig5", "rk")
    agents: list[Proc] = []
    recorder = None
    try:
        agents = start_agents("rk", range(3), ep)
        for i, agent in enumerate(agents):
            agent.wait_for(rf"READY agent id={i}")
        recorder = Proc(["record", "--out", str(crash), "--swarm", "rk", "--connect", ep])
        recorder.wait_for(r"READY record")
        with Watch("client", ep) as watch:
            watch.follow("tfa/rk")
            first = watch.wait(lambda: watch.states[-1] if watch.states else None, 20, "a state")
            # Let the recorder run 3 s of world time, then kill it while traffic flows.
            watch.wait(lambda: watch.states[-1].t >= first.t + 3.0, 30, "3 s of world time")
            recorder.signal(signal.SIGKILL)
            assert recorder.popen.wait(10) == -signal.SIGKILL
            with watch.cond:
                seen_at_kill = watch.states[-1].t  # the newest state on the wire at the kill
    finally:
        if recorder is not None:
            recorder.stop()
        codes = [a.stop() for a in agents]
        world_code = world.stop()
    assert codes == [0, 0, 0] and world_code == 0
    assert not crash.exists()  # never a half-written file under the output's name
    assert main(["recover", str(partial_path(crash)), str(fixed)]) == 0  # what the kill left
    states = [WorldState.decode(m.data) for m in iter_messages(fixed, types=["world_state"])]
    assert len(states) >= 20, f"only {len(states)} states recovered"
    ticks = [s.tick for s in states]
    assert ticks == sorted(ticks)
    lost = seen_at_kill - states[-1].t
    assert lost <= 1.0, f"lost {lost:.3f} s of world state (last recovered t={states[-1].t})"
    assert {m.tfa_type for m in iter_messages(fixed)} >= {"world_state", "command"}
    assert read_metadata(fixed)["scenario"]["name"] == "fig5"
    print(f"recovered {len(states)} states; lost {lost:.3f} s of world time at the kill")
