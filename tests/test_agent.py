"""``tfa agent``: its own clock (unit), and as a real process over real Zenoh on loopback.

The integration tests start real ``tfa agent`` and ``tfa world`` processes on free ports; the
hold-still test answers the agent's sense queries from a real router session of the test, so
that it can stop and restart answering while still watching the agent's commands.
"""

from __future__ import annotations

import itertools
import json
import math
import signal

import numpy as np
import pytest
import zenoh
from hypothesis import given
from hypothesis import strategies as st

from agents.controller import Observation, Params, decide
from agents.process import AgentOptions, observation_of
from agents.timing import JITTER_BLOCK, ON_TIME_FRACTION, Schedule, TickLog
from protocol import Keys, SenseReply, SenseRequest
from tests.procs import Proc, endpoint, free_port, start_agents, start_world
from tests.swarm_helpers import Watch, ask_stats

# --------------------------------------------------------------------------- unit: timing


@given(seed=st.integers(0, 2**32 - 1), rid=st.integers(0, 10**6),
       spread=st.floats(0.0, 0.5), jitter=st.floats(0.0, 0.5))
def test_schedule_rate_phase_and_jitter_stay_in_bounds(seed: int, rid: int, spread: float,
                                                       jitter: float) -> None:
    s = Schedule.draw(10.0, spread, jitter, seed, rid, start=100.0)
    assert 10.0 * (1 - spread) <= s.rate_hz <= 10.0 * (1 + spread)
    assert 0.0 <= s.phase < s.period
    dues = [s.due(k) for k in range(50)]
    for k, due in enumerate(dues):
        offset = due - s.nominal(k)
        assert 0.0 <= offset <= jitter * s.period + 1e-12
    assert all(b > a for a, b in itertools.pairwise(dues))


def test_schedule_is_reproducible_per_seed_and_id_and_differs_across_ids() -> None:
    a = Schedule.draw(10.0, 0.1, 0.1, seed=7, robot_id=3, start=0.0)
    b = Schedule.draw(10.0, 0.1, 0.1, seed=7, robot_id=3, start=0.0)
    c = Schedule.draw(10.0, 0.1, 0.1, seed=7, robot_id=4, start=0.0)
    assert (a.rate_hz, a.phase) == (b.rate_hz, b.phase)
    assert [a.due(k) for k in range(20)] == [b.due(k) for k in range(20)]
    assert (a.rate_hz, a.phase) != (c.rate_hz, c.phase)


def test_jitter_drawn_in_blocks_is_the_generators_stream_tick_by_tick() -> None:
    """``agents.timing`` rule 4: the jitter of tick k is the generator's (k + 3)-th number
    (after the rate and the phase), across block boundaries."""
    s = Schedule.draw(10.0, 0.1, 0.3, seed=11, robot_id=2, start=1.0)
    rng = np.random.default_rng([11, 2])
    rng.random(2)  # the rate and the phase
    for k in range(3 * JITTER_BLOCK + 5):
        assert s.due(k) == s.nominal(k) + 0.3 * s.period * float(rng.random())


def test_schedule_does_not_drift_and_skips_ticks_a_period_behind() -> None:
    s = Schedule.draw(10.0, 0.0, 0.0, seed=1, robot_id=0, start=5.0)
    assert s.nominal(100_000) == pytest.approx(5.0 + s.phase + 10_000.0, abs=1e-6)
    assert s.next_index(3, now=s.nominal(3) + 0.05) == 3        # late, but within a period
    late = s.next_index(3, now=s.nominal(3) + 0.75)              # 7.5 periods behind
    assert late == 10 and s.nominal(late) <= s.nominal(3) + 0.75 < s.nominal(late) + s.period


def test_tick_log_counts_on_time_late_and_unanswered_ticks() -> None:
    log = TickLog(period=0.1)
    limit = ON_TIME_FRACTION * 0.1
    log.add(due=1.0, started=1.001, commanded=1.003, answered=True)          # on time
    log.add(due=1.1, started=1.1 + limit, commanded=1.1 + limit + 0.01, answered=True)  # late
    log.add(due=1.2, started=1.2, commanded=1.25, answered=False)             # no reply
    log.skip(due=1.3)
    out = log.summary()
    assert out["ticks"] == 4 and out["answered"] == 2 and out["skipped"] == 1
    assert out["on_time"] == pytest.approx(1 / 4)
    assert out["latency_ms"]["max"] == pytest.approx(10.0)
    assert out["lateness_ms"]["max"] == pytest.approx(limit * 1e3)
    window = log.summary(since=1.05, until=1.15, raw=True)
    assert window["ticks"] == 1 and window["raw"]["due_s"] == [1.1]


def test_tick_log_memory_is_bounded_and_drops_are_counted() -> None:
    log = TickLog(period=0.1, capacity=8)
    for k in range(21):
        if k % 3:
            log.add(due=k * 0.1, started=k * 0.1, commanded=k * 0.1 + 0.002, answered=True)
        else:
            log.skip(due=k * 0.1)
        assert len(log.due) <= 8 and len(log.due) == len(log.ran) == len(log.latency)
    out = log.summary(raw=True)
    assert out["dropped"] + out["ticks"] == 21
    held = [k * 0.1 for k in range(out["dropped"], 21)]  # the newest ticks, in order
    assert out["raw"]["due_s"] == pytest.approx(held)
    assert out["skipped"] == sum(1 for k in range(out["dropped"], 21) if k % 3 == 0)
    with pytest.raises(ValueError, match="capacity"):
        TickLog(period=0.1, capacity=1)


def test_sense_reply_becomes_the_controllers_observation() -> None:
    reply = SenseReply(id=2, seq=9, t=0.0, neighbours=np.array([[8.0, 0.0], [0.0, 8.0]]),
                       obstacles=np.array([[1.0, 1.0]]), target=(3.0, -4.0))
    obs = observation_of(reply)
    np.testing.assert_array_equal(obs.neighbours, reply.neighbours)
    np.testing.assert_array_equal(obs.obstacles, reply.obstacles)
    np.testing.assert_array_equal(obs.target, [3.0, -4.0])
    params = Params(d_u=5.0, mode="flock")
    np.testing.assert_array_equal(decide(obs, params),
                                  decide(Observation(reply.neighbours, reply.obstacles,
                                                     np.array([3.0, -4.0])), params))
    assert observation_of(SenseReply(id=0, seq=1, t=0.0)).target is None


def test_agent_options_reject_bad_input() -> None:
    with pytest.raises(ValueError, match="sense timeout"):
        AgentOptions(robot_id=0, sense_timeout=0.0)
    with pytest.raises(Exception, match="bad-id"):
        AgentOptions(robot_id=-1)


# --------------------------------------------------------------------------- integration

NEIGHBOURS = np.array([[8.0, 0.0], [0.0, 8.0]])  # with d_u = 5 (fig5) the robot must move


@pytest.mark.integration
def test_agent_holds_still_when_the_world_stops_answering_and_resumes() -> None:
    ep = endpoint(free_port())
    keys = Keys("hold")
    with Watch("router", ep) as watch:
        watch.follow(keys.prefix)

        def answer(query: zenoh.Query) -> None:
            req = SenseRequest.decode(query.payload.to_bytes())
            query.reply(query.key_expr, SenseReply(id=req.id, seq=req.seq, t=0.0,
                                                   neighbours=NEIGHBOURS).encode())

        queryable = watch.session.declare_queryable(keys.sense(0), answer)
        with Proc(["agent", "--id", "0", "--swarm", "hold", "--scenario", "fig5",
                   "--connect", ep, "--report-timing"]) as agent:
            agent.wait_for(r"READY agent id=0")
            moving = watch.wait(lambda: [c for c in watch.commands if c.vel != (0.0, 0.0)],
                                10, "a moving command")
            assert moving[0].id == 0 and math.hypot(*moving[0].vel) > 0.5
            queryable.undeclare()
            agent.wait_for(r"holding still")
            mark = len(watch.commands)
            held = watch.wait(lambda: watch.commands[mark:] if len(watch.commands) >= mark + 5
                              else None, 10, "commands while not answered")
            assert all(c.vel == (0.0, 0.0) for c in held[1:])
            seqs = [c.seq for c in held]
            assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
            queryable = watch.session.declare_queryable(keys.sense(0), answer)
            agent.wait_for(r"resuming")
            mark = len(watch.commands)
            watch.wait(lambda: [c for c in watch.commands[mark:] if c.vel != (0.0, 0.0)],
                       10, "moving again")
            assert agent.stop() == 0
        queryable.undeclare()
    timing = json.loads(agent.output.strip().splitlines()[-1])
    assert timing["id"] == 0 and timing["answered"] < timing["ticks"]
    assert 0.08 < timing["period_s"] < 0.12  # fig5: 10 Hz ± 10%


@pytest.mark.integration
def test_agent_resumes_when_the_world_process_returns() -> None:
    world, ep = start_world("fig5", "back", n=3)
    try:
        with Proc(["agent", "--id", "0", "--swarm", "back", "--connect", ep]) as agent:
            agent.wait_for(r"READY agent id=0")
            assert world.stop() == 0
            agent.wait_for(r"holding still")
            world, _ = start_world("fig5", "back", n=3, ep=ep)
            agent.wait_for(r"resuming", timeout=20)
            with Watch("client", ep) as watch:
                watch.follow("tfa/back")
                watch.wait(lambda: [c for c in watch.commands if c.vel != (0.0, 0.0)],
                           10, "commands of the resumed agent")

                def alive_stats() -> dict | None:
                    """The world's stats once it counts a robot alive and a command of it (a
                    2 s query each): it counts commands on its physics tick, after they came."""
                    got = ask_stats(watch.session, Keys("back"), timeout=2.0)
                    ok = got and got.get("alive") and got["traffic"].get("commands", 0) > 0
                    return got if ok else None
                stats = watch.wait(alive_stats, 10, "stats")
                assert stats["alive"] == 1 and stats["traffic"]["commands"] > 0
            assert agent.stop() == 0
    finally:
        assert world.stop() == 0


@pytest.mark.integration
def test_agent_started_before_the_world_waits_for_it() -> None:
    """A Zenoh client cannot open without its router: the agent retries until the world is up."""
    ep = endpoint(free_port())
    with Proc(["agent", "--id", "1", "--swarm", "early", "--connect", ep]) as agent:
        agent.wait_for(r"no router yet, holding still")
        world, _ = start_world("fig5", "early", n=3, ep=ep)
        with world:
            agent.wait_for(r"READY agent id=1", timeout=30)
            assert agent.stop() == 0
            assert world.stop() == 0


def test_agent_that_never_finds_a_router_fails_clearly() -> None:
    ep = endpoint(free_port())
    with Proc(["agent", "--id", "1", "--connect", ep, "--connect-wait", "0.5"]) as agent:
        code = agent.wait(30)
    assert code == 2, agent.output
    assert "cannot open a zenoh session" in agent.output and "Traceback" not in agent.output


@pytest.mark.integration
def test_sigkilled_agent_is_noticed_through_liveliness_and_its_body_stops() -> None:
    world, ep = start_world("fig5", "kill", n=3)
    with world:
        agents = start_agents("kill", range(3), ep)
        try:
            with Watch("client", ep) as watch:
                watch.follow("tfa/kill")
                for a in agents:
                    a.wait_for(r"READY agent")
                watch.wait(lambda: any(s.alive.all() and np.abs(s.vel[2]).max() > 0
                                       for s in watch.states), 10, "robot 2 moving")
                agents[2].signal(signal.SIGKILL)
                watch.wait(lambda: ("tfa/kill/alive/2", "delete") in watch.liveliness, 10,
                           "the token of agent 2 to vanish")
                (first,) = watch.wait(lambda: next(((i,) for i, s in enumerate(watch.states)
                                                    if not s.alive[2]), None), 10,
                                      "robot 2 marked gone")
                later = watch.wait(lambda: watch.states[first:] if len(watch.states) > first + 5
                                   else None, 10, "states after the kill")
                assert all(not s.alive[2] and s.alive[:2].all() for s in later)
                np.testing.assert_array_equal(np.array([s.pos[2] for s in later]),
                                              np.repeat(later[0].pos[2][None], len(later), 0))
                assert all(np.all(s.vel[2] == 0) for s in later)
            codes = [agents[0].stop(sig=signal.SIGTERM), *(a.stop() for a in agents[1:])]
            assert codes[:2] == [0, 0] and codes[2] == -signal.SIGKILL  # SIGTERM exits 0 too
        finally:
            for a in agents:
                a.stop()
    assert world.popen.returncode == 0
