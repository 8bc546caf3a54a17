"""``tfa world`` as a real process on loopback: bad input, liveliness, served exchanges, exit.

Every world here is a real ``tfa world`` router on a free port; every peer is a real Zenoh
client session (in this process, or a subprocess that is SIGKILLed).
"""

from __future__ import annotations

import json
import math
import signal
import socket
import sys
import threading
from collections.abc import Callable, Iterator
from pathlib import Path

import msgpack
import numpy as np
import pytest
import zenoh

from deploy.zenoh.config import session_config
from protocol import Command, Keys, ProtocolError, SenseExchange, SenseRequest, WorldState
from tests.procs import Proc, endpoint, free_port, start_world
from tests.world_contract import ZenohPort, row_of
from world.batch import BatchSim
from world.counters import decode_stats
from world.scenario import parse

pytestmark = pytest.mark.integration

SWARM = "svc"
SEED = 11
SCENARIO = """
[scenario]
name = "service"
mode = "aggregate"
n = 4
duration = 10.0
dt = 0.02
seed = 11

[swarm]
sr = 30.0
d_u = 4.0
box_size = [12.0, 12.0]

[runtime]
state_rate_hz = 50.0
watchdog = 2.0
dead_body = "{dead_body}"
"""

#: A robot's session that only declares its token and commands (0.5, 0) at 20 Hz until killed.
TOKEN_HOLDER = """
import sys, time, zenoh
from deploy.zenoh.config import session_config
from protocol import Command, Keys
ep, swarm, rid = sys.argv[1], sys.argv[2], int(sys.argv[3])
keys = Keys(swarm)
with zenoh.open(session_config("client", connect=[ep])) as s:
    token = s.liveliness().declare_token(keys.alive(rid))
    print("TOKEN", flush=True)
    seq = 0
    while True:
        seq += 1
        s.put(keys.cmd(rid), Command(id=rid, seq=seq, t=time.monotonic(), vel=(0.5, 0.0)).encode())
        time.sleep(0.05)
"""


def service_world(tmp: Path, dead_body: str = "stay", extra: tuple[str, ...] = ()
                  ) -> tuple[Proc, str]:
    """A ready ``tfa world`` of ``SCENARIO`` (written to ``tmp``) on a fresh endpoint."""
    path = tmp / f"service-{dead_body}.toml"
    path.write_text(SCENARIO.format(dead_body=dead_body), encoding="utf-8")
    ep = endpoint(free_port())
    return start_world(path, SWARM, *extra, ep=ep,
                       ready=r"^READY world swarm=svc n=\d+ listen=" + ep)


def wait_state(port: ZenohPort, pred: Callable[[WorldState], bool], what: str,
               seconds: float = 10.0) -> WorldState:
    """Advances tick by tick until ``pred(state)``; fails after ``seconds`` of world time."""
    state = port.advance(0.0)
    t_end = state.t + seconds
    while not pred(state):
        assert state.t < t_end, f"never: {what}; last state t={state.t} vel={state.vel} " \
                                f"alive={state.alive}"
        state = port.advance(port.info().tick)
    return state


def stats(port: ZenohPort) -> dict:
    return decode_stats(port.get(port.keys.stats))


def final_stats(world: Proc) -> dict:
    line = world.wait_for(r"^FINAL world stats=(\{.*\})$", timeout=20)
    return json.loads(line.group(1))


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Proc, str]]:
    proc, ep = service_world(tmp_path_factory.mktemp("world"))
    with proc:
        yield proc, ep


@pytest.fixture
def port(world: tuple[Proc, str]) -> Iterator[ZenohPort]:
    with ZenohPort(session_config("client", connect=[world[1]]), SWARM, timeout=5) as p:
        yield p


def _cmd_map(**changes: object) -> bytes:
    base = {"type": "command", "v": 1, "id": 0, "seq": 1, "t": 0.0, "vel": [0.1, 0.0]}
    return msgpack.packb({**base, **changes}, use_bin_type=True)


def _sense_map(**changes: object) -> bytes:
    base = {"type": "sense_request", "v": 1, "id": 0, "seq": 1, "t": 0.0}
    return msgpack.packb({**base, **changes}, use_bin_type=True)


def test_malformed_input_is_rejected_and_counted(world: tuple[Proc, str],
                                                 port: ZenohPort) -> None:
    keys = Keys(SWARM)
    good = Command(id=0, seq=1, t=0.0, vel=(0.1, 0.0)).encode()
    huge = _cmd_map(vel=b"\0" * (2 << 20))
    bad_cmds = {  # (key, payload) -> expected reason
        (keys.cmd(0), b"\xc1\xff\x00garbage"): "not-msgpack",
        (keys.cmd(0), good[:-4]): "not-msgpack",
        (keys.cmd(0), _cmd_map(vel=[math.nan, 0.0])): "not-finite",
        (keys.cmd(0), _cmd_map(v=99)): "bad-version",
        (keys.cmd(0), huge): "too-large",
        (keys.cmd(0), _cmd_map(id=1)): "id-mismatch",
        (keys.cmd(3), msgpack.packb([1, 2, 3])): "not-a-map",
        (keys.cmd(99), _cmd_map(id=99)): "unknown-robot",
        (f"{keys.prefix}/cmd/007", _cmd_map(id=7)): "bad-key",
        (keys.cmd(2), _cmd_map(extra=1, id=2)): "unknown-field",
    }
    # BLOCK, not Zenoh's default DROP for puts: the 2 MiB put can fill the send queue, and a
    # put dropped by the sender never reaches the world to be counted
    for (key, payload), _ in bad_cmds.items():
        port.session.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK)
    bad_queries = {
        (keys.sense(0), b"\xc1"): "not-msgpack",
        (keys.sense(0), SenseRequest(id=0, seq=1, t=0.0).encode()[:-2]): "not-msgpack",
        (keys.sense(0), None): "not-msgpack",
        (keys.sense(0), _sense_map(t=math.inf)): "not-finite",
        (keys.sense(0), _sense_map(v=3)): "bad-version",
        (keys.sense(0), _sense_map(t=b"\0" * (2 << 20))): "too-large",
        (keys.sense(1), _sense_map(id=0)): "id-mismatch",
        (keys.sense(50), _sense_map(id=50)): "unknown-robot",
        (f"{keys.prefix}/sense/x1", _sense_map()): "bad-key",
        (keys.sense(0), _sense_map(type="command")): "bad-type",
    }
    for (key, payload), reason in bad_queries.items():
        with pytest.raises(ProtocolError) as err:
            port.get(key, payload)
        assert err.value.reason == reason, (key, err.value)
    expected: dict[str, int] = {}
    for group, channel in ((bad_cmds, "cmd"), (bad_queries, "sense")):
        for reason in group.values():
            expected[f"{channel}/{reason}"] = expected.get(f"{channel}/{reason}", 0) + 1
    # puts are asynchronous: poll the stats queryable until every put was seen
    deadline = port.advance(0.0).t + 5.0
    while (snap := stats(port))["rejected_total"] < len(bad_cmds) + len(bad_queries):
        assert port.advance(0.1).t < deadline, snap
    assert snap["rejected"] == expected
    # the world still works, and nothing moved: bodies are where the batch sim starts them
    reply = port.sense(SenseRequest(id=0, seq=5, t=0.0))
    assert reply.seq == 5 and len(reply.neighbours) == 3
    state = port.advance(0.1)
    start = BatchSim(parse(SCENARIO.format(dead_body="stay")), SEED).positions
    np.testing.assert_array_equal(state.pos, start)
    assert not state.vel.any()


def test_served_exchange_only_while_matched(port: ZenohPort) -> None:
    keys = port.keys
    before = stats(port)["traffic"].get("exchanges_published", 0)
    port.sense(SenseRequest(id=1, seq=1, t=0.0))
    assert stats(port)["traffic"].get("exchanges_published", 0) == before
    got: list[SenseExchange] = []
    cond = threading.Condition()

    def on_served(sample: object) -> None:
        with cond:
            got.append(SenseExchange.decode(sample.payload.to_bytes()))  # type: ignore[attr-defined]
            cond.notify_all()

    sub = port.session.declare_subscriber(keys.served(1), on_served)
    deadline = port.advance(0.0).t + 5.0
    seq = 10
    while stats(port)["served_matched"] < 1:  # the world learns of the subscriber
        assert port.advance(0.02).t < deadline
    seq += 1
    reply = port.sense(SenseRequest(id=1, seq=seq, t=1.5))
    with cond:
        assert cond.wait_for(lambda: got, timeout=5), "no SenseExchange published"
    ex = got[-1]
    assert ex.request == SenseRequest(id=1, seq=seq, t=1.5)
    assert ex.reply.seq == seq and ex.reply.t == reply.t
    np.testing.assert_array_equal(ex.reply.neighbours, reply.neighbours)
    # Nobody listens to served/2, but the world tracks one wildcard (served/*), not a key per
    # robot: it publishes robot 2's exchange too, and Zenoh delivers it to no one.
    port.sense(SenseRequest(id=2, seq=1, t=0.0))
    sub.undeclare()
    while stats(port)["served_matched"] > 0:
        assert port.advance(0.02).t < deadline + 5
    published = stats(port)["traffic"]["exchanges_published"]
    port.sense(SenseRequest(id=1, seq=seq + 1, t=0.0))
    assert published == before + 2
    assert [ex.request.id for ex in got] == [1]
    assert stats(port)["traffic"]["exchanges_published"] == published


def _kill_token_holder(port: ZenohPort, ep: str, rid: int) -> tuple[WorldState, Proc]:
    holder = Proc([sys.executable, "-c", TOKEN_HOLDER, ep, SWARM, str(rid)], raw=True)
    holder.wait_for("^TOKEN$")
    moving = wait_state(port, lambda s: s.vel[row_of(s, rid)][0] == 0.5,
                        f"robot {rid} moving under its commands")
    assert moving.alive[row_of(moving, rid)]
    holder.signal(signal.SIGKILL)
    assert holder.stop() == -signal.SIGKILL
    return moving, holder


def test_vanished_token_stops_body_which_stays_sensed(world: tuple[Proc, str],
                                                      port: ZenohPort) -> None:
    rid = 3
    _kill_token_holder(port, world[1], rid)
    gone = wait_state(port, lambda s: not s.alive[row_of(s, rid)], f"robot {rid} not alive")
    later = port.advance(0.2)
    r = row_of(later, rid)
    assert not later.alive[r] and not later.vel[r].any()
    np.testing.assert_array_equal(later.pos[r], gone.pos[row_of(gone, rid)])
    assert later.alive[[row_of(later, i) for i in (0, 1, 2)]].all()
    # the body stays: robot 0 still senses it where the state says it is
    reply = port.sense(SenseRequest(id=0, seq=99, t=0.0))
    rel = later.pos[r] - later.pos[row_of(later, 0)]
    assert np.min(np.hypot(*(reply.neighbours - rel).T)) < 1e-9
    assert "robot 3 is gone" in world[0].output


def test_real_agent_is_tracked_and_its_body_stops_when_killed(world: tuple[Proc, str],
                                                              port: ZenohPort) -> None:
    """A real ``tfa agent`` process: it is seen alive and commanding; SIGKILL makes it gone."""
    rid = 1
    before = stats(port)
    with Proc(["agent", "--id", str(rid), "--swarm", SWARM, "--connect", world[1]]) as agent:
        agent.wait_for(rf"^READY agent id={rid}$")
        deadline = port.advance(0.0).t + 10.0
        while (now := stats(port))["traffic"].get("commands", 0) <= \
                before["traffic"].get("commands", 0) + 5:
            assert port.advance(0.05).t < deadline, now
        assert now["alive"] == before["alive"] + 1
        agent.signal(signal.SIGKILL)
        assert agent.stop() == -signal.SIGKILL
    state = wait_state(port, lambda s: not s.alive[row_of(s, rid)], f"agent {rid} gone")
    r = row_of(state, rid)
    assert not state.vel[r].any()
    later = port.advance(0.1)
    np.testing.assert_array_equal(later.pos[row_of(later, rid)], state.pos[r])
    assert stats(port)["gone"] == before["gone"] + 1


def test_remove_mode_seed_n_flags_and_sigterm(tmp_path: Path) -> None:
    proc, ep = service_world(tmp_path, "remove", ("--n", "5", "--seed", "3"))
    with proc, ZenohPort(session_config("client", connect=[ep]), SWARM, timeout=5) as port:
        first = port.advance(0.0)
        scen = parse(SCENARIO.format(dead_body="remove"), overrides=["scenario.n=5"])
        np.testing.assert_array_equal(first.pos, BatchSim(scen, 3).positions)
        assert port.info().ids == (0, 1, 2, 3, 4)
        assert parse(port.info().scenario).scenario.seed == 3  # the run's seed, in WorldInfo
        rid = 4
        _kill_token_holder(port, ep, rid)
        state = wait_state(port, lambda s: rid not in s.ids, f"robot {rid} removed from state")
        assert state.ids.tolist() == [0, 1, 2, 3]
        reply = port.sense(SenseRequest(id=0, seq=1, t=0.0))
        assert len(reply.neighbours) == 3, reply.neighbours
        code = proc.stop(sig=signal.SIGTERM)
    assert code == 0, proc.output
    final = final_stats(proc)
    assert final["gone"] == 1 and final["traffic"]["tokens_down"] == 1


def test_snapshot_resumes_bodies(tmp_path: Path) -> None:
    """A snapshot taken after a body moved restarts a world with every body where it was."""
    snap = tmp_path / "snap.toml"
    proc, ep = service_world(tmp_path, "stay", ("--snapshot", str(snap), "--snapshot-every",
                                              "0.1"))
    with proc, ZenohPort(session_config("client", connect=[ep]), SWARM, timeout=5) as port:
        port.command(Command(id=2, seq=1, t=0.0, vel=(0.0, -1.0)))
        wait_state(port, lambda s: s.vel[2][1] == -1.0, "robot 2 moving")
        port.command(Command(id=2, seq=2, t=0.0, vel=(0.0, 0.0)))
        still = wait_state(port, lambda s: not s.vel.any(), "robot 2 stopped")
        while stats(port)["traffic"].get("snapshots", 0) < 2:  # periodic ones are written
            port.advance(0.05)
        assert proc.stop() == 0, proc.output
    last_tick = final_stats(proc)["tick"]  # the snapshot on exit is taken after the last tick
    resumed_from = parse(snap.read_text(encoding="utf-8"), str(snap))
    assert resumed_from.swarm.start == "positions"
    np.testing.assert_array_equal(np.array(resumed_from.swarm.positions), still.pos)
    again, ep2 = start_world(snap, SWARM)
    with again:
        with ZenohPort(session_config("client", connect=[ep2]), SWARM) as port2:
            first = port2.advance(0.0)
            np.testing.assert_array_equal(first.pos, still.pos)
            later = port2.advance(0.2)
        assert again.stop() == 0
    # World time goes on from the snapshot: ticks count on from the last one, t = tick * dt.
    dt = resumed_from.scenario.dt
    assert last_tick > 0 and first.tick >= last_tick, (first.tick, last_tick)
    assert later.tick > first.tick and later.t >= last_tick * dt
    for state in (first, later):
        assert state.t == state.tick * dt
    assert final_stats(again)["tick"] > last_tick


def test_exit_prints_counters(world: tuple[Proc, str]) -> None:
    """Runs last in this module: SIGINT, exit 0, final counters agree with what was sent."""
    proc = world[0]
    assert proc.stop() == 0, proc.output
    final = final_stats(proc)
    assert final["rejected"]["cmd/id-mismatch"] == 1
    assert final["rejected"]["sense/unknown-robot"] == 1
    assert final["gone"] == 2  # the token holder and the real agent
    assert "world: final t=" in proc.output


def test_user_errors_exit_2_without_traceback() -> None:
    with Proc(["world", "no-such-scenario", "--listen", endpoint(free_port())]) as proc:
        code = proc.wait(30)
    assert code == 2
    assert "no scenario 'no-such-scenario'" in proc.output
    assert "Traceback" not in proc.output
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        ep = endpoint(busy.getsockname()[1])
        with Proc(["world", "--listen", ep]) as proc:
            code = proc.wait(30)
    assert code == 2, proc.output
    assert "cannot open the zenoh session" in proc.output
    assert "Traceback" not in proc.output
