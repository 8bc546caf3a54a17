"""Agents forked from the preloaded forkserver (``deploy.launch.forked``): real processes on
free loopback ports.

The fork is safe only because importing zenoh starts no thread and no runtime; the first test
checks exactly that, in a fresh interpreter, before the others rely on it.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from deploy.launch.launcher import Launcher, SwarmSpec
from tests.procs import free_port
from tests.swarm_helpers import alive

pytestmark = pytest.mark.integration

#: Imports zenoh in the parent (no thread may appear), forks, and only then opens sessions: a
#: queryable in one child answers a query from another. Prints the thread counts.
FORK_AFTER_IMPORT = textwrap.dedent("""
    import os, sys
    threads = lambda: len(os.listdir("/proc/self/task"))
    import numpy, msgpack
    before = threads()
    import zenoh
    print("threads", before, threads(), flush=True)
    ep = sys.argv[1]
    up_r, up_w = os.pipe()      # the server child: its queryable is declared
    done_r, done_w = os.pipe()  # the client child: its query is over

    def session(kind):
        conf = zenoh.Config()
        conf.insert_json5("mode", '"peer"')
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5(kind + "/endpoints", '["%s"]' % ep)
        return zenoh.open(conf)

    server = os.fork()
    if server == 0:
        with session("listen") as s:
            q = s.declare_queryable("t/q", lambda query: query.reply("t/q", b"pong"))
            os.write(up_w, b"1")
            os.read(done_r, 1)
            q.undeclare()
        os._exit(0)
    os.read(up_r, 1)
    client = os.fork()
    if client == 0:
        with session("connect") as s:
            got = [r.ok.payload.to_bytes() for r in s.get("t/q", timeout=10) if r.ok]
        os.write(done_w, b"1")
        os._exit(0 if got == [b"pong"] else 1)
    codes = [os.waitstatus_to_exitcode(os.waitpid(p, 0)[1]) for p in (client, server)]
    print("codes", *codes, flush=True)
""")


def _cmdline(pid: int) -> list[str]:
    return [a for a in Path(f"/proc/{pid}/cmdline").read_bytes().decode().split("\0") if a]


def _ppid(pid: int) -> int:
    return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])


def _read(log: Path) -> str:
    return log.read_text(encoding="utf-8") if log.exists() else ""


def test_importing_zenoh_starts_no_thread_and_sessions_open_after_a_fork() -> None:
    out = subprocess.run([sys.executable, "-c", FORK_AFTER_IMPORT,
                          f"tcp/127.0.0.1:{free_port()}"], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    lines = dict(line.split(" ", 1) for line in out.stdout.splitlines())
    before, after = lines["threads"].split()
    assert after == before, out.stdout  # zenoh's import adds no thread: nothing to break a fork
    assert lines["codes"] == "0 0", out.stdout  # the query crossed two forked sessions


def test_forked_agents_are_processes_and_groups_of_their_own(tmp_path: Path) -> None:
    port = free_port()
    with Launcher(SwarmSpec(scenario="fig5", n=2, port=port, log_dir=tmp_path,
                            startup_timeout=60)) as launcher:
        agents = [p for p in launcher.parts if p.name.startswith("agent")]
        servers = set()
        for i, part in enumerate(agents):
            pid = part.popen.pid
            assert os.getpgid(pid) == pid and os.getsid(pid) == pid
            argv = _cmdline(pid)  # what ps shows: the command line it replaces
            assert argv[:6] == [sys.executable, "-m", "deploy.child", "agent", "--id", str(i)]
            assert f"tcp/127.0.0.1:{port}" in argv
            servers.add(_ppid(pid))
        assert len(servers) == 1 and os.getpid() not in servers  # both forked by one server
        assert "multiprocessing.forkserver" in " ".join(_cmdline(servers.pop()))
        logs = [tmp_path / f"agent-{i}.log" for i in range(2)]
        deadline = time.monotonic() + 20  # each prints its READY line to its own log file
        while not all(f"id={i}" in _read(log) for i, log in enumerate(logs)):
            assert time.monotonic() < deadline, [_read(log) for log in logs]
            time.sleep(0.1)  # the line is in a file: polled, as the launcher reads logs
        assert [_read(log).splitlines()[0] for log in logs] == ["READY agent id=0",
                                                                 "READY agent id=1"]
    assert launcher.exit_codes == {"world": 0, "agent 0": 0, "agent 1": 0}


def test_forked_agents_die_with_their_forkserver(tmp_path: Path) -> None:
    with Launcher(SwarmSpec(scenario="fig5", n=2, port=free_port(), log_dir=tmp_path,
                            startup_timeout=60)) as launcher:
        pids = [p.popen.pid for p in launcher.parts if p.name.startswith("agent")]
        os.kill(_ppid(pids[0]), signal.SIGKILL)
        deadline = time.monotonic() + 20  # SIGTERM (the parent-death signal): a clean exit
        while not all(not alive(pid) for pid in pids) and time.monotonic() < deadline:
            time.sleep(0.1)  # polling /proc for absence; there is no signal to wait on
        assert all(not alive(pid) for pid in pids)
    # With their server gone, their exit codes are lost (multiprocessing reports 255).
    assert launcher.exit_codes == {"world": 0, "agent 0": 255, "agent 1": 255}
