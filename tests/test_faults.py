"""Faults on a real swarm: agents SIGKILLed or SIGSTOPped, the world or the router SIGKILLed and
restarted.

Every part is a real process (``tfa world``, ``tfa agent``, ``tfa record``) on a free loopback
port; the test watches through a real Zenoh client session (``tests.swarm_helpers.Watch``) and
waits on arrivals, never on sleeps. Agents stamp each ``Command`` with their monotonic clock,
which is the same system-wide clock as this process's ``time.monotonic``, so resume times are
measured from those stamps.
"""

from __future__ import annotations

import signal
import time
from pathlib import Path

import numpy as np
import pytest

from deploy.recording.mcap_io import iter_messages
from protocol import LivelinessEvent
from tests.procs import Proc, endpoint, free_port, start_agents, start_world, stop_all
from tests.swarm_helpers import Watch
from world.scenario import parse

pytestmark = pytest.mark.integration

WATCHDOG = 0.5  # s, fig5's runtime.watchdog (the default)
DT = 0.1        # s, fig5's physics tick
V_MAX = 1.0     # units/s, fig5's control.v_max


def test_sigkill_20_percent_of_agents_world_and_survivors_carry_on(tmp_path: Path) -> None:
    n, killed = 10, (3, 7)
    ep, out, swarm = endpoint(free_port()), tmp_path / "kill.mcap", "fk"
    world, _ = start_world("fig5", swarm, n=n, ep=ep)
    with world:
        recorder = Proc(["record", "--out", str(out), "--swarm", swarm, "--connect", ep])
        agents: list[Proc] = []
        try:
            recorder.wait_for(r"READY record out=")
            agents = start_agents(swarm, range(n), ep)
            with Watch("client", ep) as watch:
                watch.follow(f"tfa/{swarm}")
                for a in agents:
                    a.wait_for(r"READY agent", timeout=60)
                watch.wait(lambda: any(s.alive.all() for s in watch.states), 20, "all alive")
                for i in killed:
                    agents[i].signal(signal.SIGKILL)
                for i in killed:
                    watch.wait(lambda i=i: (f"tfa/{swarm}/alive/{i}", "delete")
                               in watch.liveliness, 10, f"the token of agent {i} to vanish")
                with watch.cond:
                    mark_states, mark_cmds = len(watch.states), len(watch.commands)
                survivors = set(range(n)) - set(killed)
                watch.wait(lambda: survivors <= {c.id for c in watch.commands[mark_cmds:]},
                           10, "a command from every survivor after the kills")
                later = watch.wait(lambda: watch.states[mark_states:]
                                   if len(watch.states) >= mark_states + 10 else None,
                                   10, "ten world states after the kills")
                times = [s.t for s in later]
                assert times == sorted(times) and times[-1] > times[0]  # the world ticks on
                last = later[-1]
                assert not last.alive[list(killed)].any()
                assert last.alive[sorted(survivors)].all()
                assert np.all(last.vel[list(killed)] == 0)  # dead bodies stay put
            recorder.signal(signal.SIGINT)  # before the survivors leave: their exits delete too
            assert recorder.wait(20) == 0, recorder.output
        finally:
            recorder.stop()
            codes = stop_all(agents)
    assert world.popen.returncode == 0
    assert [codes[i] for i in killed] == [-signal.SIGKILL] * len(killed)
    assert [c for i, c in enumerate(codes) if i not in killed] == [0] * (n - len(killed)), \
        [(c, a.output[-2000:]) for i, (c, a) in enumerate(zip(codes, agents, strict=True))
         if i not in killed]
    events = [(m.topic, LivelinessEvent.decode(m.data).kind) for m in iter_messages(out)
              if m.tfa_type == "liveliness"]
    deleted = sorted(int(t.rsplit("/", 1)[1]) for t, kind in events
                     if kind == "delete" and "/alive/" in t and "/world/" not in t)
    assert deleted == sorted(killed), events
    assert {int(t.rsplit("/", 1)[1]) for t, kind in events
            if kind == "put" and "/world/" not in t} == set(range(n))


def test_sigstopped_agent_stops_within_the_watchdog_and_resumes_on_sigcont() -> None:
    n, rid = 5, 2
    ep, swarm = endpoint(free_port()), "fs"
    world, _ = start_world("fig5", swarm, n=n, ep=ep)
    with world:
        agents = start_agents(swarm, range(n), ep)
        try:
            with Watch("client", ep) as watch:
                watch.follow(f"tfa/{swarm}")
                for a in agents:
                    a.wait_for(r"READY agent", timeout=60)
                moving = watch.wait(lambda: next((s for s in reversed(watch.states)
                                                  if s.alive.all() and s.vel[rid].any()), None),
                                    10, f"robot {rid} moving")
                agents[rid].signal(signal.SIGSTOP)
                with watch.cond:  # world time at the stop is at least the latest state's
                    t_stop = watch.states[-1].t if watch.states else moving.t
                    mark = len(watch.states)
                stopped = watch.wait(lambda: next((k for k in range(mark, len(watch.states))
                                                   if not watch.states[k].vel[rid].any()), None),
                                     10, f"robot {rid}'s body to stop")
                delay = watch.states[stopped].t - t_stop
                assert delay <= WATCHDOG + 2 * DT + 1e-9, delay
                held = watch.wait(lambda: watch.states[stopped:stopped + 8]
                                  if len(watch.states) >= stopped + 8 else None,
                                  10, "states while the agent is stopped")
                assert all(not s.vel[rid].any() for s in held)
                np.testing.assert_array_equal(np.array([s.pos[rid] for s in held]),
                                              np.repeat(held[0].pos[rid][None], len(held), 0))
                with watch.cond:
                    last_seq = max(c.seq for c in watch.commands if c.id == rid)
                agents[rid].signal(signal.SIGCONT)
                watch.wait(lambda: [c for c in watch.commands if c.id == rid and c.seq > last_seq],
                           10, f"agent {rid} commanding again")
                assert all(s.alive[rid] for s in watch.states[mark:])  # never declared gone
                print(f"\nSIGSTOP: body stopped {delay:.2f} s of world time after the stop "
                      f"(watchdog {WATCHDOG} s)")
        finally:
            codes = stop_all(agents)
    assert world.popen.returncode == 0, world.output
    assert codes == [0] * n, [(c, a.output[-2000:]) for c, a in zip(codes, agents, strict=True)
                              if c]


def test_world_sigkilled_and_restarted_from_its_snapshot(tmp_path: Path) -> None:
    n = 5
    ep, swarm, snap = endpoint(free_port()), "fw", tmp_path / "world.snap.toml"
    world, _ = start_world("fig5", swarm, "--snapshot", str(snap), "--snapshot-every", "0.5",
                           n=n, ep=ep)
    agents: list[Proc] = []
    try:
        agents = start_agents(swarm, range(n), ep)
        for a in agents:
            a.wait_for(r"READY agent", timeout=60)
        with Watch("client", ep) as watch:  # a client: it reconnects to the restarted world
            watch.follow(f"tfa/{swarm}")
            watch.wait(lambda: len(watch.states) >= 12, 10, "world states")  # > 1 snapshot
            world.signal(signal.SIGKILL)
            assert world.wait(10) == -signal.SIGKILL
            with watch.cond:
                mark = len(watch.states)
            for a in agents:
                a.wait_for(r"no sense reply, holding still", timeout=10)
            saved = parse(snap.read_text(encoding="utf-8"), str(snap))
            assert saved.swarm.start == "positions"
            snap_pos = np.array(saved.swarm.positions)
            assert snap_pos.shape == (n, 2)

            world, _ = start_world(snap, swarm, ep=ep)
            ready = time.monotonic()
            firsts = watch.wait(lambda: _first_moves(watch, n, ready), 10,
                                "a moving command from every agent")
            first_state = watch.wait(lambda: watch.states[mark] if len(watch.states) > mark
                                     else None, 10, "a state of the restarted world")
        resume = max(firsts.values()) - ready
        assert resume < 2.0, firsts
        # world time goes on from the snapshot's tick; bodies start at the snapshot and move at
        # most v_max per second of world time since it (none: bit-for-bit equality)
        assert saved.runtime.start_tick > 0
        assert first_state.tick >= saved.runtime.start_tick, first_state
        since = first_state.t - saved.runtime.start_tick * saved.scenario.dt
        drift = np.linalg.norm(first_state.pos - snap_pos, axis=1)
        assert np.all(drift <= V_MAX * since + 1e-9), (drift, since)
        for a in agents:
            a.wait_for(r"world answers again, resuming", timeout=10)
        print(f"\nworld restart: every agent commanding a move within {resume:.3f} s of the "
              f"restarted world's READY (upper bound; first state t={first_state.t:.2f} s, "
              f"max drift from snapshot {drift.max():.3f})")
    finally:
        codes = stop_all(agents)
        world_code = world.stop()
    assert codes == [0] * n and world_code == 0


def _first_moves(watch: Watch, n: int, since: float) -> dict[int, float] | None:
    """Agent id -> stamp of its first non-zero command stamped after ``since`` (all n or None)."""
    firsts: dict[int, float] = {}
    for c in watch.commands:
        if c.t >= since and any(c.vel) and c.id not in firsts:
            firsts[c.id] = c.t
    return firsts if len(firsts) == n else None


def test_router_sigkilled_and_restarted_every_client_comes_back(tmp_path: Path) -> None:
    """A standalone router dies and comes back on the same endpoint: the world, the agents and
    the recorder are its clients; they reconnect by themselves and the swarm moves again."""
    n = 3
    ep, swarm, out = endpoint(free_port()), "fr", tmp_path / "router.mcap"
    router = Proc(["router", "--listen", ep])
    parts: list[Proc] = []
    try:
        router.wait_for(r"^READY router")
        world = Proc(["world", "fig5", "--n", str(n), "--swarm", swarm, "--mode", "client",
                      "--connect", ep, "--status-every", "0"])
        parts.append(world)
        world.wait_for(r"^READY world")
        recorder = Proc(["record", "--out", str(out), "--swarm", swarm, "--connect", ep])
        parts.append(recorder)
        recorder.wait_for(r"READY record out=")
        agents = start_agents(swarm, range(n), ep)
        parts += agents
        for a in agents:
            a.wait_for(r"READY agent", timeout=60)
        router.signal(signal.SIGKILL)
        assert router.wait(10) == -signal.SIGKILL
        for a in agents:
            a.wait_for(r"no sense reply, holding still", timeout=10)
        router = Proc(["router", "--listen", ep])
        router.wait_for(r"^READY router")
        ready, ready_ns = time.monotonic(), time.time_ns()
        with Watch("client", ep) as watch:
            watch.follow(f"tfa/{swarm}")
            firsts = watch.wait(lambda: _first_moves(watch, n, ready), 15,
                                "a moving command from every agent")
            watch.wait(lambda: any(s.alive.all() for s in watch.states), 10,
                       "a world state with every robot alive again")
            watch.wait(lambda: len(watch.states) >= 5, 10, "five world states")
        resume = max(firsts.values()) - ready
        assert resume < 3.0, firsts
        print(f"\nrouter restart: every agent commanding a move within {resume:.3f} s of the "
              "new router's READY")
        codes = stop_all(parts[2:]) + stop_all(parts[1:2]) + stop_all(parts[:1])
        assert codes == [0] * len(parts), [p.output[-1500:] for p in parts]
    finally:
        for p in parts:
            p.stop()
        assert router.stop() == 0, router.output
    after = [m for m in iter_messages(out, ["world_state"]) if m.log_time > ready_ns]
    assert len(after) >= 3  # the recorder resubscribed by itself
