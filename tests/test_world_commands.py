"""The world takes commands on its physics tick (``world.service`` rule 4), and a failed loop.

``arrival`` is pure and checked with hypothesis. The rest runs a real ``WorldService`` router
session on a free loopback port in this process (so its core can be read), with real client
sessions putting commands on it.
"""

from __future__ import annotations

import io
import math
import threading
import time

import pytest
import zenoh
from hypothesis import given
from hypothesis import strategies as st

from deploy.zenoh.config import session_config
from protocol import Command, Keys
from tests.procs import endpoint, free_port
from world.scenario import parse
from world.service import WorldService, arrival

SCEN = """
[scenario]
name = "commands"
mode = "aggregate"
n = 3
duration = 10.0
dt = 0.05
[swarm]
sr = 20.0
d_u = 4.0
box_size = [8.0, 8.0]
[runtime]
watchdog = 5.0
"""

ns = st.integers(0, 2**63 - 1)
mono = st.floats(-1e6, 1e6)


@given(stamp=ns, wall=ns, now=mono, back=st.floats(0.0, 10.0))
def test_arrival_is_the_stamp_clamped_to_the_time_since_the_last_drain(
        stamp: int, wall: int, now: float, back: float) -> None:
    since = now - back
    at = arrival(stamp, wall, now, since)
    assert since <= at <= now
    age = (wall - stamp) * 1e-9
    if since <= now - age <= now:  # a plausible stamp is taken as it is
        assert at == now - age


@given(wall=ns, now=mono)
def test_a_command_without_stamp_arrived_at_the_drain(wall: int, now: float) -> None:
    assert arrival(None, wall, now, now - 1.0) == now


def _world(log: io.StringIO) -> tuple[WorldService, str]:
    ep = endpoint(free_port())
    svc = WorldService(parse(SCEN), "cmds", 0, session_config("router", listen=[ep]),
                       status_every=0.0, log=log)
    return svc, ep


def _matched(pub: zenoh.Publisher, timeout: float = 10.0) -> None:
    seen = threading.Event()
    listener = pub.declare_matching_listener(lambda s: seen.set() if s.matching else None)
    try:
        status = pub.matching_status  # a MatchingStatus object in zenoh-python 1.10
        if not bool(getattr(status, "matching", status)):
            assert seen.wait(timeout), "the world's command subscriber never matched"
    finally:
        listener.undeclare()


@pytest.mark.integration
def test_commands_wait_for_the_tick_then_apply_stamped_with_their_arrival() -> None:
    log = io.StringIO()
    svc, ep = _world(log)
    keys = Keys("cmds")
    with svc, zenoh.open(session_config("client", connect=[ep])) as s:
        pubs = [s.declare_publisher(keys.cmd(i), congestion_control=zenoh.CongestionControl.BLOCK)
                for i in range(3)]
        for pub in pubs:
            _matched(pub)
        sent = time.monotonic()
        for i, pub in enumerate(pubs):
            pub.put(Command(id=i, seq=1, t=sent, vel=(0.25 * (i + 1), 0.0)).encode())
        # 3000 more on robot 0, unpaced: the channel holds them all for the next drains.
        for seq in range(2, 3002):
            pubs[0].put(Command(id=0, seq=seq, t=sent, vel=(0.5, -0.5)).encode())
        done = time.monotonic()
        deadline = done + 20.0
        while svc.counters.snapshot()["traffic"].get("commands", 0) < 3003:
            assert time.monotonic() < deadline, svc.counters.snapshot()
            time.sleep(0.01)  # polling the service's own counter: no signal to wait on here
        with svc.core.lock:
            vel, at = svc.core.cmd_vel.copy(), svc.core.cmd_at.copy()
    assert svc.counters.snapshot()["rejected"] == {}
    assert vel.tolist() == [[0.5, -0.5], [0.5, 0.0], [0.75, 0.0]]  # each robot's latest
    # Stamped when the world's router received them: after the first put, and no later than
    # the drain, which came after the last put (the router's wall clock, mapped to monotonic:
    # a few ms of slack for the two clocks' reading).
    assert all(sent - 0.005 <= a for a in at), (sent, at)
    assert all(a <= time.monotonic() for a in at)
    assert at[1] <= done + 0.005 and at[2] <= done + 0.005
    assert not svc.failed


@pytest.mark.integration
def test_a_failed_physics_loop_stops_the_service_and_says_so() -> None:
    log = io.StringIO()
    svc, _ = _world(log)

    def boom(now: float) -> None:
        raise RuntimeError("a bug in step")

    svc.core.step = boom  # type: ignore[method-assign]
    with svc:
        assert svc.wait(10.0), "the service did not stop"
    assert svc.failed
    assert "RuntimeError: a bug in step" in log.getvalue()
    assert "world: physics loop failed; stopping" in log.getvalue()


@pytest.mark.integration
def test_the_service_closes_while_a_flood_of_commands_fills_its_channel() -> None:
    log = io.StringIO()
    svc, ep = _world(log)
    keys = Keys("cmds")
    closed, done = threading.Event(), threading.Event()
    last_put = [math.inf]
    payload = Command(id=0, seq=1, t=0.0, vel=(0.1, 0.0)).encode()
    svc.__enter__()
    try:
        with zenoh.open(session_config("client", connect=[ep])) as s:
            pub = s.declare_publisher(keys.cmd(0),
                                      congestion_control=zenoh.CongestionControl.BLOCK)
            _matched(pub)
            svc.stop()  # the physics loop ends: nothing empties the channel any more

            def flood() -> None:
                while not closed.is_set():
                    try:
                        pub.put(payload)  # BLOCK: waits while the world's channel is full
                    except zenoh.ZError:
                        return
                    last_put[0] = time.monotonic()

            threading.Thread(target=flood, daemon=True).start()
            deadline = time.monotonic() + 20.0
            # The channel is full once a put has waited 0.3 s (the loop drained every 0.05 s).
            while not time.monotonic() - last_put[0] > 0.3:
                assert time.monotonic() < deadline, "the flood never filled the channel"
                time.sleep(0.05)
            # A Zenoh thread now waits on the full channel: closing must not wait for it.
            threading.Thread(target=lambda: (svc.__exit__(None, None, None), done.set()),
                             daemon=True).start()
            ok = done.wait(10.0)
            closed.set()
    finally:
        if not done.is_set():
            svc.stop()
    assert ok, "the world service did not close within 10 s"
    assert not svc.failed
