"""Hostile input: 1e5 generated payloads at a real world, and garbage sense replies at an agent.

The payloads come from the seeded pure generator ``tests.hostile_payloads``. The world test sends
the bulk as puts on the command keys (cheap, congestion control BLOCK, so none is dropped on
the way) and a smaller share as sense queries (pipelined through one Querier per key). It
reads the world's stats queryable and checks that every payload was rejected, counted under
the reason the protocol's own decoder gives, that the world's RSS stayed bounded, and that a
small fig5-like swarm still converges afterwards. The agent test is a fake world (a router
session in this process) that answers each of the agent's sense queries with a hostile reply.
"""

from __future__ import annotations

import json
import signal
import threading
import time
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh
from hypothesis import given, settings
from hypothesis import strategies as st

from deploy.scenario import load
from deploy.zenoh_config import session_config
from protocol import Command, Keys, SenseRequest
from tests.hostile_payloads import KINDS, OVERSIZED_EVERY, Hostile, expected_reason, generate
from tests.procs import Proc, endpoint, free_port
from tests.swarm_helpers import Watch
from world.counters import decode_stats
from world.metrics import aggregations, edge_fraction_within, select_neighbours

N = 5
SR, D_U = 20.0, 5.0               # fig5
TOTAL = 100_000                   # payloads at the world
QUERIES = 10_000                  # of which sense queries (the rest: command puts)
WARMUP = 0.2                      # share of both sent before the first RSS reading
#: RSS growth allowed from the end of the warm-up (20% of the payloads, every kind, oversized
#: ones included) to the end of the flood (the other 80 000). The world keeps nothing per
#: message (fixed counters, one latest command per robot). The first 20 000 grow RSS by ~25 MB
#: here (Zenoh buffer pools and allocator arenas, sized by the ~1 MiB oversized messages); the
#: 80 000 after them added 2-8 MB in repeated runs, and rounds of 33 000 in a row added 0.1,
#: 0.2, 2.3 MB (no trend). A leak of 150 bytes per message would add 12 MB over the 80 000.
RSS_BOUND_MB = 12.0


# ------------------------------------------------------------------------------ unit: generator
@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), message=st.sampled_from(
    ["command", "sense_request", "sense_reply"]))
def test_every_generated_payload_is_rejected_and_the_generator_is_seeded(seed: int,
                                                                          message: str) -> None:
    items = list(generate(seed, 400, message, range(N)))
    assert items == list(generate(seed, 400, message, range(N)))
    assert items != list(generate(seed + 1, 400, message, range(N)))
    for item in items:
        assert 0 <= item.key_id < N
        assert expected_reason(message, item) is not None, (item.kind, item.payload[:80])


def test_generator_covers_every_kind_including_oversized() -> None:
    items = list(generate(0, 2 * OVERSIZED_EVERY, "command", range(N)))
    assert set(KINDS) | {"oversized"} == {i.kind for i in items}
    assert [expected_reason("command", i) for i in items if i.kind == "oversized"] == \
        ["too-large", "too-large"]
    assert {expected_reason("command", i) for i in items if i.kind == "wrong-id"} == \
        {"id-mismatch"}


# ------------------------------------------------------------------------------ world
def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise AssertionError(f"no VmRSS for pid {pid}")


def world_stats(session: zenoh.Session, keys: Keys) -> dict:
    for reply in session.get(keys.stats, timeout=5.0):
        if reply.ok is not None:
            return decode_stats(reply.ok.payload.to_bytes())
    raise AssertionError("the world did not answer its stats query")


def wait_rejected(session: zenoh.Session, keys: Keys, total: int, timeout: float = 60) -> dict:
    """Polls the stats queryable (each query is the pacing) until ``total`` were rejected."""
    deadline = time.monotonic() + timeout
    while True:
        stats = world_stats(session, keys)
        if stats["rejected_total"] >= total or time.monotonic() > deadline:
            return stats


@pytest.fixture
def world() -> Iterator[tuple[Proc, str]]:
    ep = endpoint(free_port())
    with Proc(["world", "fig5", "--n", str(N), "--swarm", "hw", "--listen", ep,
               "--set", "swarm.box_size=[8.0, 8.0]", "--status-every", "0"]) as proc:
        proc.wait_for(r"^READY world")
        yield proc, ep
        assert proc.stop() == 0, proc.output[-3000:]


def _flood_commands(session: zenoh.Session, keys: Keys, items: list[Hostile], counted: int,
                    window: int = 5_000) -> None:
    """Puts every item on its command key, at most ``window`` ahead of the world's count.

    ``counted`` is the world's ``rejected_total`` before the first put. The window keeps
    Zenoh's queues short: unpaced floods on this loaded 2-core machine lost a few puts in
    transport now and then (cause not pinned down), and a lost put never reaches the world's
    counters. Waiting for each publisher to match the world's subscriber comes first.
    """
    pubs = {i: session.declare_publisher(keys.cmd(i),
                                         congestion_control=zenoh.CongestionControl.BLOCK,
                                         reliability=zenoh.Reliability.RELIABLE)
            for i in range(N)}
    try:
        for pub in pubs.values():  # a publisher drops puts until it knows the world's subscriber
            _wait_matching(pub)
        for k, item in enumerate(items, 1):
            pubs[item.key_id].put(item.payload)
            if k % window == 0:
                wait_rejected(session, keys, counted + k - window)
    finally:
        for pub in pubs.values():
            pub.undeclare()


def _wait_matching(pub: zenoh.Publisher, timeout: float = 10.0) -> None:
    matched = threading.Event()
    listener = pub.declare_matching_listener(
        lambda status: matched.set() if status.matching else None)
    try:
        status = pub.matching_status  # a MatchingStatus in zenoh-python 1.10
        if not bool(getattr(status, "matching", status)):
            assert matched.wait(timeout), f"no subscriber matched {pub.key_expr}"
    finally:
        listener.undeclare()


def _flood_queries(session: zenoh.Session, keys: Keys, items: list[Hostile],
                   batch: int = 250) -> Counter[str]:
    """Sends every item as a sense query; returns the replies by ok/err."""
    queriers = {i: session.declare_querier(keys.sense(i), timeout=20.0) for i in range(N)}
    got: Counter[str] = Counter()
    try:
        for start in range(0, len(items), batch):
            handlers = [queriers[it.key_id].get(payload=it.payload)
                        for it in items[start:start + batch]]
            for handler in handlers:
                for reply in handler:
                    got["ok" if reply.ok is not None else "err"] += 1
    finally:
        for q in queriers.values():
            q.undeclare()
    return got


@pytest.mark.integration
def test_world_rejects_1e5_hostile_payloads_counts_each_stays_bounded_and_still_works(
        world: tuple[Proc, str]) -> None:
    proc, ep = world
    keys = Keys("hw")
    cmds = list(generate(6, TOTAL - QUERIES, "command", range(N)))
    queries = list(generate(7, QUERIES, "sense_request", range(N)))
    expected = Counter(f"cmd/{expected_reason('command', i)}" for i in cmds)
    expected += Counter(f"sense/{expected_reason('sense_request', i)}" for i in queries)
    w_cmds, w_queries = int(WARMUP * len(cmds)), int(WARMUP * len(queries))
    with zenoh.open(session_config("client", connect=[ep])) as session:
        warm = _flood_queries(session, keys, queries[:w_queries])
        _flood_commands(session, keys, cmds[:w_cmds], w_queries)
        assert wait_rejected(session, keys, w_cmds + w_queries)["rejected_total"] == \
            w_cmds + w_queries
        rss0 = rss_mb(proc.popen.pid)
        started = time.monotonic()
        _flood_commands(session, keys, cmds[w_cmds:], w_cmds + w_queries)
        put_s = time.monotonic() - started
        replies = warm + _flood_queries(session, keys, queries[w_queries:])
        sent_s = time.monotonic() - started
        stats = wait_rejected(session, keys, TOTAL)
        done_s = time.monotonic() - started
        rss1 = rss_mb(proc.popen.pid)
    assert replies == Counter({"err": QUERIES})  # every query answered, with an error
    short = {k: n - stats["rejected"].get(k, 0) for k, n in expected.items()
             if stats["rejected"].get(k, 0) != n}
    assert stats["rejected"] == dict(expected), short  # each under the decoder's reason
    assert stats["rejected_total"] == TOTAL
    assert "commands" not in stats["traffic"] and "served" not in stats["traffic"]
    assert stats["waiting"] == N                  # nothing was taken for a robot
    assert rss1 - rss0 < RSS_BOUND_MB, (rss0, rss1)
    n_after = TOTAL - w_cmds - w_queries
    print(f"\nhostile: {TOTAL} payloads ({TOTAL - QUERIES} command puts, {QUERIES} sense "
          f"queries); after the warm-up, {n_after}: {len(cmds) - w_cmds} puts in {put_s:.1f} s, "
          f"all sent in {sent_s:.1f} s, all counted in {done_s:.1f} s; world RSS "
          f"{rss0:.1f} -> {rss1:.1f} MB")
    _swarm_converges(ep, keys)


def _swarm_converges(ep: str, keys: Keys) -> None:
    """Five agents on the flooded world reach one aggregation with every edge within ±5%."""
    agents = [Proc(["agent", "--id", str(i), "--swarm", "hw", "--connect", ep])
              for i in range(N)]
    try:
        with Watch("client", ep) as watch:
            watch.follow(keys.prefix)
            for a in agents:
                a.wait_for(r"READY agent", timeout=60)

            def converged() -> bool:
                if not watch.states or not watch.states[-1].alive.all():
                    return False
                pos = watch.states[-1].pos
                i1, i2 = select_neighbours(pos, SR)
                return (edge_fraction_within(pos, i1, i2, D_U) == 1.0
                        and aggregations(pos, SR, D_U) == 1)
            watch.wait(converged, 40, "the swarm to converge after the flood")
    finally:
        for a in agents:
            a.signal(signal.SIGINT)
        codes = [a.wait(20) for a in agents]
    assert codes == [0] * N


# ------------------------------------------------------------------------------ agent
class FakeWorld:
    """A router session answering every sense query with the next hostile reply."""

    def __init__(self, ep: str, swarm: str, items: list[Hostile], err_every: int) -> None:
        self.keys = Keys(swarm)
        self.items = iter(items)
        self.err_every = err_every
        self.served: list[Hostile | None] = []   # None: answered with reply_err
        self.seqs: list[int] = []
        self.commands: list[Command] = []
        self.mute = False
        self.cond = threading.Condition()
        self.session = zenoh.open(session_config("router", listen=[ep]))
        self._held = [
            self.session.declare_queryable(self.keys.sense_all, self._on_sense),
            self.session.declare_subscriber(f"{self.keys.prefix}/cmd/*", self._on_cmd),
        ]

    def _on_sense(self, query: zenoh.Query) -> None:
        with self.cond:
            if self.mute:
                return
            req = SenseRequest.decode(query.payload.to_bytes())
            self.seqs.append(req.seq)
            if len(self.seqs) % self.err_every == 0:
                self.served.append(None)
                query.reply_err(b"hostile")
            else:
                item = next(self.items)
                self.served.append(item)
                query.reply(str(query.key_expr), item.payload)
            self.cond.notify_all()

    def _on_cmd(self, sample: zenoh.Sample) -> None:
        with self.cond:
            self.commands.append(Command.decode(sample.payload.to_bytes()))
            self.cond.notify_all()

    def wait(self, predicate: object, timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        with self.cond:
            while not predicate():  # type: ignore[operator]
                left = deadline - time.monotonic()
                assert left > 0, f"timed out waiting for {what}"
                self.cond.wait(min(left, 0.5))

    def close(self) -> None:
        for item in self._held:
            item.undeclare()
        self.session.close()


@pytest.mark.integration
def test_agent_fed_hostile_sense_replies_holds_still_and_counts_each(tmp_path: Path) -> None:
    ep, answers = endpoint(free_port()), 600
    scen = tmp_path / "fast.toml"
    scen.write_text(load("fig5", ["runtime.agent_rate_hz=200"]).to_toml(), encoding="utf-8")
    items = list(generate(8, answers, "sense_reply", [0]))
    fake = FakeWorld(ep, "ha", items, err_every=13)
    try:
        with Proc(["agent", "--id", "0", "--swarm", "ha", "--connect", ep, "--scenario",
                   str(scen), "--sense-timeout", "1.0", "--report-timing"]) as agent:
            fake.wait(lambda: len(fake.served) >= answers - answers // 13, 60,
                      "hostile replies served")
            with fake.cond:
                fake.mute = True           # no more answers: the counts below are final
                last = max(fake.seqs)
            fake.wait(lambda: any(c.seq >= last for c in fake.commands), 20,
                      "the agent's command after the last hostile reply")
            agent.signal(signal.SIGINT)
            assert agent.wait(20) == 0, agent.output
            line = agent.wait_for(r'^(\{"id": 0, .*\})$')
        report = json.loads(line.group(1))
    finally:
        fake.close()
    served = fake.served
    expected = Counter("error-reply" if it is None else
                       ("not-mine" if expected_reason("sense_reply", it) == "id-mismatch"
                        else expected_reason("sense_reply", it)) for it in served)
    assert report["rejected"] == dict(expected)
    assert report["answered"] == 0 and "READY agent" not in agent.output
    assert fake.commands and all(c.vel == (0.0, 0.0) for c in fake.commands)  # held still
    print(f"\nagent: {len(served)} hostile replies, all refused: {dict(expected)}")
