"""``tfa spawn`` and ``deploy.launch.launcher``: real processes on free loopback ports.

Convergence of ten agent processes (fig5 with n = 10) is judged on the recorded WorldState;
start-up failures must leave nothing running (checked in /proc by the test's unique endpoint).
"""

from __future__ import annotations

import os
import re
import signal
import socket
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

from deploy.launch.capacity import Machine, agent_limit, this_machine
from deploy.launch.launcher import Launcher, SwarmSpec
from deploy.recording.mcap_io import iter_messages, read_metadata
from protocol import WorldState
from protocol.errors import ConfigError, LaunchError
from tests.procs import Proc, free_port
from tests.swarm_helpers import alive, children, leftovers
from world.metrics import frame_metrics
from world.scenario import parse

pytestmark = pytest.mark.integration


def test_ten_agent_processes_converge_in_fig5(tmp_path: Path) -> None:
    port = free_port()
    out = tmp_path / "fig5.mcap"
    # 14 s: ten agents form fig5's lattice in about 6 s here (the end is checked below)
    with Proc(["spawn", "fig5", "--n", "10", "--seed", "1", "--duration", "14",
               "--record", str(out), "--port", str(port)]) as spawn:
        spawn.wait_for(r"READY spawn n=10", timeout=60)
        assert spawn.wait(90) == 0, spawn.output
    assert "stopped 12 processes; all exited with code 0" in spawn.output
    assert leftovers(f"127.0.0.1:{port}") == []
    states = [WorldState.decode(m.data) for m in iter_messages(out, ["world_state"])]
    running = [s for s in states if len(s.ids) == 10 and s.alive.all()]
    first, last = states[0], running[-1]  # agents stop first: later states show them gone
    assert last.t >= 11.0
    start = frame_metrics(first.pos, sr=20.0, d_u=5.0)
    end = frame_metrics(last.pos, sr=20.0, d_u=5.0)
    assert start.edges_within < 0.5
    assert end.edges_within >= 0.9, end
    assert end.neighbour_error < 0.15, end
    assert read_metadata(out)["scenario"]["seed"] == "1"


def test_spawn_fails_cleanly_when_the_port_is_in_use() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        sock.listen()
        port = sock.getsockname()[1]
        with Proc(["spawn", "fig5", "--n", "2", "--port", str(port)]) as spawn:
            assert spawn.wait(30) == 2
        assert f"port {port}" in spawn.output and "already in use" in spawn.output
        assert "Traceback" not in spawn.output
        assert leftovers(f"127.0.0.1:{port}") == []


def test_launch_is_all_or_nothing_when_an_agent_exits_early(tmp_path: Path) -> None:
    port = free_port()
    missing = tmp_path / "missing.toml"
    launcher = Launcher(SwarmSpec(scenario="fig5", n=3, port=port, startup_timeout=60,
                                  record=tmp_path / "never.mcap", log_dir=tmp_path,
                                  agent_args=("--scenario", str(missing))))
    with pytest.raises(LaunchError) as err, launcher:
        pytest.fail("the launch should have failed")
    message = str(err.value)
    assert "agent" in message and "exited with code 2" in message
    assert "does not exist" in message  # the agent's own last output
    assert all(p.popen.poll() is not None for p in launcher.parts)
    assert launcher.exit_codes["world"] == 0 and launcher.exit_codes["recorder"] == 0
    assert leftovers(f"127.0.0.1:{port}") == []


#: Runs ``python -m deploy.cli ARGS`` with SIGINT ignored, as a background job of a
#: non-interactive shell starts it (``sh -c 'tfa spawn ... &'``): SIGINT must still stop it.
SIGINT_IGNORED = ["sh", "-c", "trap '' INT; exec \"$0\" -m deploy.cli \"$@\"", sys.executable]


@pytest.mark.parametrize("started", ["plain", "with SIGINT ignored"])
def test_ctrl_c_stops_every_process_cleanly(started: str) -> None:
    port = free_port()
    args = ["spawn", "fig5", "--n", "3", "--duration", "600", "--port", str(port)]
    raw = started != "plain"
    with Proc([*SIGINT_IGNORED, *args] if raw else args, raw=raw) as spawn:
        spawn.wait_for(r"READY spawn n=3", timeout=60)
        assert len(leftovers(f"127.0.0.1:{port}")) == 4  # world + 3 agents
        spawn.wait_for(r"alive=3/3")
        spawn.signal(signal.SIGINT)
        spawn.wait_for(r"spawn: interrupted")
        spawn.signal(signal.SIGINT)  # an impatient second Ctrl-C must not cut the stop short
        assert spawn.wait(60) == 0, spawn.output
    assert "interrupted" in spawn.output
    assert "stopped 4 processes; all exited with code 0" in spawn.output
    assert leftovers(f"127.0.0.1:{port}") == []


def test_a_sigkilled_spawn_leaves_no_orphans(tmp_path: Path) -> None:
    port = free_port()
    marker = f"127.0.0.1:{port}"
    out = tmp_path / "killed.mcap"
    with Proc(["spawn", "fig5", "--n", "3", "--duration", "600", "--port", str(port),
               "--record", str(out)]) as spawn:
        spawn.wait_for(r"READY spawn n=3", timeout=60)
        spawn.wait_for(r"alive=3/3")
        assert len(leftovers(marker)) == 5  # world, recorder, 3 agents
        server = [pid for pid, cmd in children(spawn.popen.pid) if "forkserver" in cmd]
        assert len(server) == 1  # the agents' forkserver
        os.kill(spawn.popen.pid, signal.SIGKILL)  # the launcher alone: its forkserver lives on
        assert spawn.wait(10) == -signal.SIGKILL
    deadline = time.monotonic() + 20  # each part stops as on SIGTERM: a bounded, clean exit
    while (leftovers(marker) or alive(server[0])) and time.monotonic() < deadline:
        time.sleep(0.1)  # polling /proc for absence; there is no signal to wait on
    assert leftovers(marker) == [] and not alive(server[0])  # nor is the forkserver left
    kinds = {m.tfa_type for m in iter_messages(out)}  # the recorder finalised on SIGTERM
    assert {"world_state", "command", "liveliness"} <= kinds
    assert read_metadata(out)["scenario"]["name"] == "fig5"


def test_launcher_rejects_a_bad_scenario_before_starting_anything(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[scenario]\nname = 'x'\n", encoding="utf-8")
    with pytest.raises(ConfigError, match="missing required"):
        Launcher(SwarmSpec(scenario=str(bad), port=free_port()))


def test_spawn_set_overrides_the_scenario_of_every_part(tmp_path: Path) -> None:
    port = free_port()
    out = tmp_path / "set.mcap"
    with Proc(["spawn", "fig5", "--n", "2", "--duration", "3", "--port", str(port),
               "--set", "control.v_max=0.25", "--set", "swarm.d_u=4.5",
               "--record", str(out)]) as spawn:
        spawn.wait_for(r"READY spawn n=2", timeout=60)
        assert spawn.wait(60) == 0, spawn.output
    recorded = parse(read_metadata(out)["scenario"]["toml"], "recorded")  # the world's WorldInfo
    assert recorded.control.v_max == 0.25 and recorded.swarm.d_u == 4.5 and recorded.n == 2
    speeds = [np.hypot(*WorldState.decode(m.data).vel.T).max()
              for m in iter_messages(out, ["world_state"])]
    assert max(speeds) <= 0.25 + 1e-12  # the world clamps to the overridden v_max
    assert leftovers(f"127.0.0.1:{port}") == []


def test_spawn_set_with_an_unknown_key_is_one_line_and_starts_nothing() -> None:
    port = free_port()
    with Proc(["spawn", "fig5", "--n", "2", "--port", str(port),
               "--set", "control.nope=1"]) as spawn:
        assert spawn.wait(30) == 2
    assert spawn.output.strip().splitlines() == [
        "tfa spawn: error: --set 'control.nope=1': unknown key control.nope for "
        "world/scenario/shipped/fig5.toml"], spawn.output
    assert leftovers(f"127.0.0.1:{port}") == []


def test_a_failed_start_up_leaves_no_empty_spawn_folder(tmp_path: Path,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))  # where mkdtemp puts tfa-spawn-*
    port = free_port()
    launcher = Launcher(SwarmSpec(scenario="fig5", n=2, port=port, startup_timeout=0.01))
    with pytest.raises(LaunchError, match="not ready in time"), launcher:
        pytest.fail("the launch should have failed")
    assert list(tmp_path.glob("tfa-spawn-*")) == []
    assert leftovers(f"127.0.0.1:{port}") == []


def test_a_failed_start_up_keeps_and_names_a_spawn_folder_with_logs(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    port = free_port()
    launcher = Launcher(SwarmSpec(scenario="fig5", n=2, port=port, startup_timeout=60,
                                  agent_args=("--scenario", str(tmp_path / "missing.toml"))))
    with pytest.raises(LaunchError) as err, launcher:
        pytest.fail("the launch should have failed")
    kept = list(tmp_path.glob("tfa-spawn-*"))
    assert len(kept) == 1 and any(kept[0].glob("agent-*.log")), kept
    assert f"agent logs kept in {kept[0]}" in str(err.value)


def test_a_spawn_larger_than_the_machine_is_refused_before_anything_starts() -> None:
    small = Machine(mem_available_mib=512 + 30 * 40 + 29, threads_free=10**6)
    with pytest.raises(ConfigError, match=r"^41 agents are more than this machine can run: at "
                                          r"most 40 \(limit: memory: 1741 MiB available"):
        Launcher(SwarmSpec(scenario="fig5", n=41, port=free_port()), small)
    Launcher(SwarmSpec(scenario="fig5", n=40, port=free_port()), small)  # fits: accepted
    few_threads = Machine(mem_available_mib=10**6, threads_free=128 + 8 * 5)
    assert agent_limit(few_threads) == (5, "threads: 168 more allowed for this user, about 8 "
                                           "per agent process")
    assert agent_limit(this_machine())[0] < 100000  # so this machine refuses the spawn below
    port = free_port()
    with Proc(["spawn", "fig5", "--n", "100000", "--port", str(port)]) as spawn:
        assert spawn.wait(30) == 2
    lines = spawn.output.splitlines()
    assert len(lines) == 1 and re.fullmatch(
        r"tfa spawn: error: 100000 agents are more than this machine can run: at most \d+ "
        r"\(limit: (memory|threads): .+ per agent process, with 512 MiB and 128 threads kept "
        r"for the world and the rest\)", lines[0]), spawn.output
    assert leftovers(f"127.0.0.1:{port}") == []
