"""``tfa spawn`` outlives its robots: agents that die are normal, a world with a snapshot returns,
and so does a router spawn started (here ``--router`` under ``local``; ``secure`` in
``tests/test_chaos.py``).

Real ``tfa spawn`` processes on free loopback ports; faults are SIGKILLs of the real children
(found in /proc by the test's unique endpoint); readiness is spawn's own lines.
"""

from __future__ import annotations

import itertools
import os
import re
import shutil
import signal
from pathlib import Path

import numpy as np
import pytest

from deploy.recording.mcap_io import iter_messages
from protocol import LivelinessEvent, WorldState
from tests.procs import Proc, free_port
from tests.swarm_helpers import leftovers, pid_of
from world.scenario import load

pytestmark = pytest.mark.integration


def spawn(port: int, n: int, *extra: str) -> Proc:
    return Proc(["spawn", "fig5", "--n", str(n), "--seed", "2", "--port", str(port), *extra])


def test_killed_agents_leave_the_swarm_running_and_spawn_exits_0(tmp_path: Path) -> None:
    port, out = free_port(), tmp_path / "loss.mcap"
    marker = f"127.0.0.1:{port}"
    with spawn(port, 4, "--duration", "10", "--record", str(out)) as proc:
        proc.wait_for(r"READY spawn n=4", timeout=60)
        proc.wait_for(r"alive=4/4")
        for rid in (1, 2):
            os.kill(pid_of(marker, f"agent --id {rid} "), signal.SIGKILL)
        proc.wait_for(r"spawn: agent 1 exited \(code -9\); the swarm runs on without it")
        proc.wait_for(r"spawn: agent 2 exited \(code -9\)")
        proc.wait_for(r"alive=2/4 .* agent_exits=2 restarts=0 down=2")
        assert proc.wait(60) == 0, proc.output
    assert "stopped 4 processes; all exited with code 0" in proc.output  # world, rec, 2 agents
    assert "during the run 2 processes exited (agent 1 code -9, agent 2 code -9)" in proc.output
    assert leftovers(marker) == []
    # The killed agents' logs are their only output: kept, and the folder named.
    kept = re.search(r"spawn: agent logs kept in (\S+)", proc.output)
    assert kept, proc.output
    folder = Path(kept.group(1))
    try:
        assert {"agent-1.log", "agent-2.log"} <= {p.name for p in folder.iterdir()}
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    gone = [LivelinessEvent.decode(m.data) for m in iter_messages(out, ["liveliness"])]
    deleted = [e.t for e in gone if e.kind == "delete" and e.key.endswith(("/1", "/2"))]
    states = [WorldState.decode(m.data) for m in iter_messages(out, ["world_state"])]
    # after the loss the world ticked on with both survivors (agents stop first at the end)
    after = [s for s in states if np.array_equal(s.alive, [True, False, False, True])]
    assert len(deleted) == 2 and after, "the world never showed robots 1 and 2 gone"
    assert after[-1].tick - after[0].tick >= 20


def test_a_killed_agent_is_restarted_with_the_same_id(tmp_path: Path) -> None:
    port, out = free_port(), tmp_path / "restart.mcap"
    marker = f"127.0.0.1:{port}"
    with spawn(port, 3, "--duration", "30", "--on-agent-exit", "restart",
               "--record", str(out)) as proc:
        proc.wait_for(r"READY spawn n=3", timeout=60)
        proc.wait_for(r"alive=3/3")
        first = pid_of(marker, "agent --id 1 ")
        os.kill(first, signal.SIGKILL)
        proc.wait_for(r"spawn: agent 1 exited \(code -9\); restarting it in 0\.5 s")
        proc.wait_for(r"spawn: agent 1 restarted with the same id")
        proc.wait_for(r"alive=3/3 .* agent_exits=1 restarts=1 down=0", timeout=30)
        assert pid_of(marker, "agent --id 1 ") != first
        proc.signal(signal.SIGINT)
        assert proc.wait(60) == 0, proc.output
    assert "stopped 5 processes; all exited with code 0" in proc.output
    assert leftovers(marker) == []
    kinds = [LivelinessEvent.decode(m.data).kind for m in iter_messages(out, ["liveliness"])
             if LivelinessEvent.decode(m.data).key.endswith("/alive/1")]
    assert kinds[:3] == ["put", "delete", "put"], kinds


def test_on_agent_exit_stop_stops_everything_and_exits_1() -> None:
    port = free_port()
    marker = f"127.0.0.1:{port}"
    with spawn(port, 2, "--duration", "60", "--on-agent-exit", "stop") as proc:
        proc.wait_for(r"READY spawn n=2", timeout=60)
        proc.wait_for(r"alive=2/2")
        os.kill(pid_of(marker, "agent --id 0 "), signal.SIGKILL)
        assert proc.wait(60) == 1, proc.output
    assert "spawn: agent 0 exited early; stopping everything" in proc.output
    assert leftovers(marker) == []


def test_the_world_exit_stops_everything_without_a_snapshot() -> None:
    port = free_port()
    marker = f"127.0.0.1:{port}"
    with spawn(port, 2, "--duration", "60") as proc:
        proc.wait_for(r"alive=2/2", timeout=60)
        os.kill(pid_of(marker, " world fig5 "), signal.SIGKILL)
        assert proc.wait(60) == 1, proc.output
    assert "spawn: world exited early; stopping everything" in proc.output
    assert leftovers(marker) == []


def test_with_a_snapshot_a_killed_world_is_restarted_and_the_agents_resume(
        tmp_path: Path) -> None:
    port, out, snap = free_port(), tmp_path / "world.mcap", tmp_path / "world.snap.toml"
    marker = f"127.0.0.1:{port}"
    with spawn(port, 3, "--duration", "40", "--snapshot", str(snap),
               "--record", str(out)) as proc:
        proc.wait_for(r"alive=3/3", timeout=60)
        proc.wait_for(r"world_t=[2-9]\.")  # a snapshot a second: at least one is written
        os.kill(pid_of(marker, " world fig5 "), signal.SIGKILL)
        proc.wait_for(rf"spawn: world exited \(code -9\); restarting it from {snap}")
        proc.wait_for(r"spawn: world restarted from .*; agents resume", timeout=60)
        proc.wait_for(r"alive=3/3 .*world_restarts=1", timeout=30)
        proc.signal(signal.SIGINT)
        assert proc.wait(60) == 0, proc.output
    assert "stopped 5 processes; all exited with code 0" in proc.output
    assert leftovers(marker) == []
    ticks = [WorldState.decode(m.data).tick for m in iter_messages(out, ["world_state"])]
    drops = [(a, b) for a, b in itertools.pairwise(ticks) if b < a]
    # the restarted world goes on from its snapshot (a second back at most), never from 0
    per_second = round(1 / load("fig5").scenario.dt)
    assert len(drops) <= 1 and all(a - b <= per_second + 1 and b > 0 for a, b in drops), drops


def test_a_world_that_cannot_restart_stops_the_swarm_as_a_failure(tmp_path: Path) -> None:
    """Its snapshot is gone when the world dies: one line, exit 1, nothing left behind."""
    port, snap = free_port(), tmp_path / "world.snap.toml"
    marker = f"127.0.0.1:{port}"
    with spawn(port, 2, "--duration", "40", "--snapshot", str(snap)) as proc:
        proc.wait_for(r"alive=2/2", timeout=60)
        proc.wait_for(r"world_t=[2-9]\.")  # a snapshot a second: one is written
        world = pid_of(marker, " world fig5 ")
        os.kill(world, signal.SIGSTOP)  # frozen, it writes no new snapshot
        snap.unlink()
        os.kill(world, signal.SIGKILL)
        assert proc.wait(60) == 1, proc.output
    assert f"world did not restart: cannot restart the world: no snapshot file {snap}" in (
        proc.output), proc.output
    assert "Traceback" not in proc.output
    assert leftovers(marker) == []


def test_with_router_a_killed_router_is_restarted_and_every_client_is_back(
        tmp_path: Path) -> None:
    port, out = free_port(), tmp_path / "router.mcap"
    marker = f"127.0.0.1:{port}"
    with spawn(port, 2, "--duration", "40", "--router", "--record", str(out)) as proc:
        proc.wait_for(rf"router on tcp/127.0.0.1:{port}, world", timeout=60)
        proc.wait_for(r"alive=2/2", timeout=60)
        first = pid_of(marker, "deploy.child router ")
        os.kill(first, signal.SIGKILL)
        proc.wait_for(r"spawn: router exited \(code -9\); restarting it on the same endpoint "
                      r"with the same credentials in 0\.5 s")
        proc.wait_for(rf"spawn: router restarted on tcp/127\.0\.0\.1:{port} ", timeout=60)
        proc.wait_for(r"spawn: router: the world and 2 agents are back", timeout=30)
        mark = proc.mark()
        proc.wait_for(r"alive=2/2 .* router_restarts=1$", since=mark)
        assert pid_of(marker, "deploy.child router ") != first
        proc.signal(signal.SIGINT)
        assert proc.wait(60) == 0, proc.output
    assert "stopped 5 processes; all exited with code 0" in proc.output  # router too
    assert "during the run 1 processes exited (router code -9)" in proc.output
    assert leftovers(marker) == []
    kinds = [e.kind for e in (LivelinessEvent.decode(m.data)
                              for m in iter_messages(out, ["liveliness"]))
             if e.key.endswith("/alive/0")]
    assert kinds[:3] == ["put", "delete", "put"], kinds  # the recorder reconnected too
