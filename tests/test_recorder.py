"""``tfa record``: the type peek (unit), and a real recorder on a real swarm (integration).

The integration test runs real ``tfa world``, ``tfa record`` and ``tfa agent`` processes on a
free loopback port, stops one agent (its token vanishes), injects undecodable bytes, stops the
recorder with SIGINT, and reads the file back with ``deploy.recording.mcap_io`` and ``tfa report``.
"""

from __future__ import annotations

import json
import signal
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from deploy.recording.mcap_io import iter_messages, read_metadata
from deploy.recording.recorder import INVALID, peek_type
from protocol import (
    Command,
    LivelinessEvent,
    SenseExchange,
    SenseReply,
    SenseRequest,
    WorldInfo,
    WorldState,
)
from tests.procs import Proc, start_agents, start_world
from tests.swarm_helpers import Watch
from world.scenario import parse

# --------------------------------------------------------------------------- unit: peek


def test_peek_type_reads_the_tag_of_every_message() -> None:
    req = SenseRequest(id=1, seq=2, t=0.5)
    rep = SenseReply(id=1, seq=2, t=0.5, neighbours=np.ones((3, 2)))
    msgs = [req, rep, Command(id=1, seq=2, t=0.5, vel=(1.0, 0.0)),
            WorldState(t=0.0, tick=0, ids=np.arange(2), pos=np.zeros((2, 2)),
                       vel=np.zeros((2, 2)), alive=np.ones(2, bool)),
            WorldInfo(swarm="s", scenario="", sr=1.0, tick=0.1, speed_limit=1.0, ids=(0,)),
            SenseExchange(request=req, reply=rep),
            LivelinessEvent(key="tfa/s/alive/1", kind="put", t=1.0)]
    for msg in msgs:
        assert peek_type(msg.encode()) == msg.TYPE


@pytest.mark.parametrize("data", [b"", b"\xc1", b"not msgpack at all", b"\x93\x01\x02\x03",
                                  b"\x81\xa1v\x01", b"\x81\xa4type\xa3foo", b"\x81\xa4type\x05",
                                  b"\x82\xa4type"])
def test_peek_type_calls_anything_else_invalid(data: bytes) -> None:
    assert peek_type(data) == INVALID


# --------------------------------------------------------------------------- integration

GARBAGE = b"\xc1 not a message"


@pytest.mark.integration
def test_recorder_writes_the_swarm_as_on_the_wire_and_finalises_on_sigint(
        tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    world, ep = start_world("fig5", "rec", n=3)
    with world:
        recorder = Proc(["record", "--out", str(out), "--swarm", "rec", "--connect", ep])
        agents: list[Proc] = []
        try:
            recorder.wait_for(r"READY record out=")
            agents = start_agents("rec", range(3), ep)
            with Watch("client", ep) as watch:
                watch.follow("tfa/rec")
                for a in agents:
                    a.wait_for(r"READY agent")
                watch.wait(lambda: len(watch.commands) >= 30, 10, "30 commands")
                assert agents[2].stop() == 0
                watch.wait(lambda: ("tfa/rec/alive/2", "delete") in watch.liveliness, 10,
                           "agent 2's token to vanish")
                watch.session.put("tfa/rec/cmd/7", GARBAGE)
                mark = len(watch.states)
                watch.wait(lambda: len(watch.states) >= mark + 3, 10, "three more states")
            recorder.signal(signal.SIGINT)
            assert recorder.wait(20) == 0
            final = recorder.wait_for(r"FINAL record out=\S+ messages=(\d+)")
            assert int(final.group(1)) > 30
        finally:
            recorder.stop()
            codes = [a.stop() for a in agents]
    assert world.popen.returncode == 0 and codes == [0, 0, 0]

    messages = list(iter_messages(out))
    kinds = Counter(m.tfa_type for m in messages)
    assert {"sense_exchange", "command", "world_state", "liveliness", "world_info",
            INVALID} <= set(kinds)
    for m in messages:
        assert m.topic.startswith("tfa/rec/") and m.log_time > 0 and m.publish_time > 0
    exchanges = [m for m in messages if m.tfa_type == "sense_exchange"]
    for m in exchanges:
        ex = SenseExchange.decode(m.data)
        assert m.topic == f"tfa/rec/world/served/{ex.request.id}"
        assert ex.reply.id == ex.request.id and ex.reply.seq == ex.request.seq
        assert ex.encode() == m.data  # bytes as on the wire
    assert {SenseExchange.decode(m.data).request.id for m in exchanges} == {0, 1, 2}
    commands = [m for m in messages if m.tfa_type == "command"]
    assert {Command.decode(m.data).id for m in commands} == {0, 1, 2}
    assert all(Command.decode(m.data).encode() == m.data for m in commands)
    states = [WorldState.decode(m.data) for m in messages if m.tfa_type == "world_state"]
    assert not states[-1].alive[2] and states[-1].alive[:2].all()
    events = [(m.topic, LivelinessEvent.decode(m.data).kind) for m in messages
              if m.tfa_type == "liveliness"]
    assert ("tfa/rec/world/alive", "put") in events
    assert events.index(("tfa/rec/alive/2", "put")) < events.index(("tfa/rec/alive/2", "delete"))
    assert [m.data for m in messages if m.tfa_type == INVALID] == [GARBAGE]

    meta = read_metadata(out)
    assert meta["run"]["source"] == "spawn" and meta["run"]["swarm"] == "rec"
    scen = parse(meta["scenario"]["toml"])
    assert meta["scenario"]["name"] == "fig5" and scen.n == 3

    with Proc(["report", str(out), "--json"]) as report:
        assert report.wait(60) == 0
    summary = json.loads(report.output)
    assert summary["source"] == "spawn" and summary["robots"] == 3


@pytest.mark.integration
@pytest.mark.skipif(not Path("/dev/full").exists(), reason="no /dev/full on this machine")
def test_a_full_disk_is_reported_not_hidden() -> None:
    """``/dev/full`` fails every write with ENOSPC: the recorder must say so and exit non-zero,
    naming the problem once (not once per message) and how to save what the file holds."""
    world, ep = start_world("fig5", "full", n=2)
    with world:
        with Proc(["record", "--out", "/dev/full", "--swarm", "full", "--connect", ep]) as rec:
            rec.wait_for(r"READY record out=/dev/full")
            with Watch("client", ep) as watch:  # enough states to fill a chunk or more
                watch.follow("tfa/full")
                watch.wait(lambda: len(watch.states) >= 15, 20, "15 world states")
            code = rec.stop()
        assert world.stop() == 0
    assert code == 2, rec.output
    assert "No space left on device" in rec.output and "tfa recover /dev/full" in rec.output
    assert "Traceback" not in rec.output
    assert rec.output.count("No space left on device") <= 2, rec.output
