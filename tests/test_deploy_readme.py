"""Every command of ``deploy/README.md``, run as written (on a free port, in a temp folder).

Each ``## `profile` `` section's ``bash`` blocks are run line by line: ``tfa ...`` lines as real
processes (router, world, agent and record waited for by their ``READY`` line, the others to
exit 0), other lines by bash. Then the agent, recorder, world and router are stopped with
SIGINT, and must exit 0 after the world applied the agent's commands and the recorder wrote
them (a test session with the recorder's own flags waits for that traffic first).
"""

from __future__ import annotations

import argparse
import json
import re
import shlex
import subprocess
import threading
from pathlib import Path

import pytest
import zenoh

from deploy.commands.record import add_arguments
from deploy.recording.mcap_io import iter_messages
from deploy.zenoh.config import config_from_args
from protocol import Keys
from tests.procs import REPO, Proc, free_port

README = REPO / "deploy" / "README.md"
SERVING = ("router", "world", "agent", "record")


def sections() -> dict[str, list[str]]:
    """``profile -> command lines`` of the README's bash blocks, in order."""
    out: dict[str, list[str]] = {}
    for part in re.split(r"^## ", README.read_text(encoding="utf-8"), flags=re.M)[1:]:
        name = re.match(r"`(\w+)`", part)
        blocks = re.findall(r"```bash\n(.*?)```", part, flags=re.S)
        if name and blocks:
            out[name.group(1)] = [ln for b in blocks for ln in b.splitlines() if ln.strip()]
    return out


def test_readme_has_a_block_per_profile() -> None:
    from deploy.zenoh.config import profiles

    found = sections()
    assert set(found) == set(profiles()), found.keys()
    for lines in found.values():
        assert {shlex.split(ln)[1] for ln in lines if ln.startswith("tfa ")} >= set(SERVING)


@pytest.mark.integration
@pytest.mark.parametrize("profile", sorted(sections()))
def test_readme_commands_run(profile: str, tmp_path: Path) -> None:
    port = free_port()
    running: dict[str, Proc] = {}
    record_line: list[str] = []
    try:
        for line in sections()[profile]:
            line = line.replace(":7447", f":{port}")
            if not line.startswith("tfa "):
                done = subprocess.run(["bash", "-c", line], cwd=tmp_path, capture_output=True,
                                      text=True, timeout=60)
                assert done.returncode == 0, (line, done.stderr)
                continue
            args = shlex.split(line)[1:]
            record_line = args if args[0] == "record" else record_line
            proc = Proc(args, cwd=tmp_path)
            if args[0] in SERVING:
                running[args[0]] = proc
                proc.wait_for(rf"^READY {args[0]}", 60)
            else:
                with proc:
                    assert proc.wait(60) == 0, (line, proc.output)
        _wait_for_traffic(record_line, tmp_path)
        procs = dict(running)
        codes = {name: running.pop(name).stop() for name in ("agent", "record", "world",
                                                              "router")}
    finally:
        for proc in reversed(list(running.values())):  # only after a failure above
            proc.stop()
    assert codes == dict.fromkeys(codes, 0), {n: procs[n].output for n in codes}
    final = procs["world"].wait_for(r"^FINAL world stats=(.*)$", 5).group(1)
    assert json.loads(final)["traffic"].get("commands", 0) >= 1, final  # the agent got through
    written = procs["record"].wait_for(r"^FINAL record out=(\S+) messages=(\d+)", 5)
    assert int(written.group(2)) > 0 and (tmp_path / written.group(1)).stat().st_size > 0
    topics = {m.topic for m in iter_messages(tmp_path / written.group(1))}
    keys = Keys()
    assert {keys.cmd(0), keys.state, keys.served(0)} <= topics, topics


def _wait_for_traffic(record_args: list[str], cwd: Path) -> None:
    """Opens a session with the recorder's own flags; waits for agent 0's command, its sense
    exchange (the world publishes those only while a recorder listens) and a world state:
    every topic the test then looks for in the recording."""
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    args = parser.parse_args(record_args[1:])
    for name in ("zenoh_config", "password_file", "certs"):  # relative to the README's folder
        if getattr(args, name, None) is not None:
            setattr(args, name, cwd / getattr(args, name))
    keys = Keys(args.swarm)
    seen: set[str] = set()
    cond = threading.Condition()

    def on_sample(sample: zenoh.Sample) -> None:
        with cond:
            seen.add(str(sample.key_expr))
            cond.notify_all()

    with zenoh.open(config_from_args(args)) as session:
        wanted = {keys.cmd(0), keys.served(0), keys.state}
        held = [session.declare_subscriber(key, on_sample) for key in wanted]
        with cond:
            assert cond.wait_for(lambda: wanted <= seen, 30), seen
        del held
