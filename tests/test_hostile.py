"""Hostile input: 1e5 generated payloads at a real world, and garbage sense replies at an agent.

The payloads come from the seeded pure generator ``tests.hostile_payloads``. The world test
sends them to every key the world listens on: command puts (the bulk: cheap; congestion
control BLOCK, so none is dropped on the way, see ``_flood_commands``), sense queries
(pipelined through one Querier per key), queries on ``world/info`` and ``world/stats`` with a
payload, an attachment or selector parameters (on the plain keys and on wildcard selectors
that also reach the sense queryable), and liveliness tokens under ``alive/`` that name no robot
of the world. It reads the world's stats queryable and checks that every payload was rejected,
counted under the reason the protocol gives, that the world's RSS stayed bounded, and that a
small fig5-like swarm still converges afterwards, while an impostor declares the live robots'
own tokens and drops them again (the world must not count a robot gone). The agent test is a
fake world (a router session in this process) that answers each of the agent's sense queries
with a hostile reply. The agent declares no subscriber, queryable or liveliness subscriber:
its only inputs are replies to its own queries (``world/info`` at start, ``sense/<id>``).

Reproduce the figures: ``/opt/tfa-venv/bin/python -m pytest tests/test_hostile.py -s``.
"""

from __future__ import annotations

import contextlib
import json
import signal
import sys
import threading
import time
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh
from hypothesis import given, settings
from hypothesis import strategies as st

from deploy.zenoh.config import session_config
from protocol import Command, Keys, SenseRequest, WorldInfo
from tests.hostile_payloads import (
    KINDS,
    OVERSIZED_EVERY,
    QUERY_KEYS,
    Hostile,
    HostileQuery,
    expected_reason,
    generate,
    generate_queries,
    generate_tokens,
    token_reason,
)
from tests.procs import REPO, Proc, endpoint, free_port, start_agents, start_world, stop_all
from tests.swarm_helpers import Watch, world_stats
from world.metrics import aggregations, edge_fraction_within, select_neighbours
from world.scenario import load

N = 5
SR, D_U = 20.0, 5.0               # fig5
TOTAL = 100_000                   # payloads at the world, of which:
QUERIES = 10_000                  # sense queries
INFO_QUERIES = 6_000              # queries on world/info and world/stats
TOKENS = 1_500                    # liveliness tokens under alive/
COMMANDS = TOTAL - QUERIES - INFO_QUERIES - TOKENS  # command puts
WARMUP = 0.2                      # share of each sent before the first RSS reading
#: RSS growth allowed from the end of the warm-up (20% of the payloads, every kind, oversized
#: ones included) to the end of the flood (the other 80 000): a leak of 150 bytes per message
#: would add 12 MB over the 80 000. The world keeps nothing per message (fixed counters, one
#: latest command per robot), so only the warm-up grows RSS for good, by ~25 MB (Zenoh buffer
#: pools and allocator arenas, sized by the ~1 MiB oversized messages), and is left out. After
#: it, the 80 000 add 1.2-7.5 MB for this mix (8 runs; 2-8 MB for command puts and sense
#: queries alone), with no trend: rounds of 33 000 in a row add 0.1, 0.2, 2.3 MB.
RSS_BOUND_MB = 12.0


# ------------------------------------------------------------------------------ unit: generator
@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), message=st.sampled_from(
    ["command", "sense_request", "sense_reply", "world_info"]))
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


def test_query_and_token_generators_are_seeded_and_every_item_is_refused() -> None:
    keys = Keys("hw")
    queries = list(generate_queries(1, 2_000))
    assert queries == list(generate_queries(1, 2_000)) != list(generate_queries(2, 2_000))
    assert {q.key for q in queries} == set(QUERY_KEYS)
    for q in queries:  # each carries what info and stats refuse, on a key that reaches one
        assert q.payload is not None or q.attachment is not None or "?" in q.selector, q
        assert reached(keys, q) & {"info", "stats"}, q.key
    tails = generate_tokens(1, 1_000, N)
    assert tails == generate_tokens(1, 1_000, N) and len(set(tails)) == 1_000
    for tail in tails:
        zenoh.KeyExpr(f"{keys.prefix}/alive/{tail}")  # a valid key expression
        assert token_reason(keys, tail, N) in ("bad-key", "unknown-robot"), tail
    assert token_reason(keys, "4", N) is None and token_reason(keys, "5", N) == "unknown-robot"
    assert {t for t in tails if not delivered(keys, t)} == {t for t in tails if "/" in t}


def test_protocol_readme_lists_the_info_and_stats_rejections() -> None:
    text = (REPO / "protocol" / "README.md").read_text(encoding="utf-8")
    assert "| `bad-query` |" in text and "`info/<reason>`, `stats/<reason>`" in text


# ------------------------------------------------------------------------------ world
def reached(keys: Keys, query: HostileQuery) -> set[str]:
    """Which of the world's queryables (``info``, ``stats``, ``sense``) the query reaches."""
    expr = zenoh.KeyExpr(f"{keys.prefix}/{query.key}")
    return {name for name, key in (("info", keys.info), ("stats", keys.stats),
                                   ("sense", keys.sense_all))
            if expr.intersects(zenoh.KeyExpr(key))}


def query_rejections(keys: Keys, queries: list[HostileQuery]) -> Counter[str]:
    """What the world counts for them: info and stats refuse each (``bad-query``); a wildcard
    that reaches the sense queryable names no robot (``bad-key``)."""
    return Counter({"info": "info/bad-query", "stats": "stats/bad-query",
                    "sense": "sense/bad-key"}[name] for q in queries for name in reached(keys, q))


def delivered(keys: Keys, tail: str) -> bool:
    """Whether a token ``alive/<tail>`` reaches the world's liveliness subscriber (alive/*)."""
    return zenoh.KeyExpr(f"{keys.prefix}/alive/{tail}").intersects(zenoh.KeyExpr(keys.alive_all))


def token_rejections(keys: Keys, tails: list[str]) -> Counter[str]:
    """Each delivered token is rejected twice: when it appears and when it vanishes. A nested
    key (``alive/1/x``) never reaches the world's ``alive/*`` subscription: Zenoh drops it."""
    return Counter(f"alive/{token_reason(keys, t, N)}" for t in tails if delivered(keys, t)
                   for _ in ("appears", "vanishes"))


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise AssertionError(f"no VmRSS for pid {pid}")


def wait_rejected(session: zenoh.Session, keys: Keys, total: int, timeout: float = 60) -> dict:
    """Polls the stats queryable (each query is the pacing) until ``total`` were rejected."""
    deadline = time.monotonic() + timeout
    while True:
        stats = world_stats(session, keys)
        if stats["rejected_total"] >= total or time.monotonic() > deadline:
            return stats


@contextlib.contextmanager
def world_proc() -> Iterator[tuple[Proc, str]]:
    """A real ``tfa world`` of ``N`` fig5 robots on a fresh loopback endpoint; exits 0."""
    proc, ep = start_world("fig5", "hw", "--set", "swarm.box_size=[8.0, 8.0]", n=N)
    with proc:
        yield proc, ep
        assert proc.stop() == 0, proc.output[-3000:]


@pytest.fixture
def world() -> Iterator[tuple[Proc, str]]:
    with world_proc() as running:
        yield running


def _flood_commands(session: zenoh.Session, keys: Keys, items: list[Hostile],
                    congestion: zenoh.CongestionControl = zenoh.CongestionControl.BLOCK) -> None:
    """Puts every item on its command key, unpaced, with congestion control BLOCK.

    BLOCK, so that every put reaches the world and its count of rejections can be checked
    exactly: under Zenoh's default for puts, DROP, a put returns at once and the sender drops
    the message when the session's tx queue is full. ``python -m tests.test_hostile`` puts
    90 000 of these payloads unpaced at a real world and reads its count: under DROP all go
    out in ~0.15 s and 63 981-67 562 of them never reach the world (5 runs); under BLOCK every
    one is counted, in 1.2-3.4 s (15 runs, 6 of them with four other busy processes on the 2
    cores). So the losses are the sender's, not the world's. Agents keep DROP on purpose: a
    command is latest-wins and held by the world's watchdog, so under congestion dropping a
    stale one is right, while blocking would stall the control loop and delay the next,
    fresher command. Each publisher first waits to match the world's subscriber.
    """
    pubs = {i: session.declare_publisher(keys.cmd(i), congestion_control=congestion,
                                         reliability=zenoh.Reliability.RELIABLE)
            for i in range(N)}
    try:
        for pub in pubs.values():  # a publisher drops puts until it knows the world's subscriber
            _wait_matching(pub)
        for item in items:
            pubs[item.key_id].put(item.payload)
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


def _flood_info(session: zenoh.Session, keys: Keys, items: list[HostileQuery],
                batch: int = 250) -> Counter[str]:
    """Sends every item as a query (all replies kept); returns the replies by ok/err."""
    got: Counter[str] = Counter()
    for start in range(0, len(items), batch):
        handlers = [session.get(f"{keys.prefix}/{q.selector}", payload=q.payload,
                                attachment=q.attachment, timeout=20.0,
                                consolidation=zenoh.ConsolidationMode.NONE)
                    for q in items[start:start + batch]]
        for handler in handlers:
            for reply in handler:
                got["ok" if reply.ok is not None else "err"] += 1
    return got


def _flood_tokens(session: zenoh.Session, keys: Keys, tails: list[str], counted: int) -> int:
    """Declares a token on each ``alive/<tail>``, waits until the world counted their arrival,
    then drops them all; returns the world's ``rejected_total`` to wait for after that."""
    live = session.liveliness()
    tokens = [live.declare_token(f"{keys.prefix}/alive/{t}") for t in tails]
    arrived = counted + sum(1 for t in tails if delivered(keys, t))
    assert wait_rejected(session, keys, arrived)["rejected_total"] == arrived
    for token in tokens:
        token.undeclare()
    return arrived + arrived - counted


@pytest.mark.integration
def test_world_rejects_1e5_hostile_payloads_counts_each_stays_bounded_and_still_works(
        world: tuple[Proc, str]) -> None:
    proc, ep = world
    keys = Keys("hw")
    cmds = list(generate(6, COMMANDS, "command", range(N)))
    sense = list(generate(7, QUERIES, "sense_request", range(N)))
    info = list(generate_queries(9, INFO_QUERIES))
    tails = generate_tokens(10, TOKENS, N)
    expected = Counter(f"cmd/{expected_reason('command', i)}" for i in cmds)
    expected += Counter(f"sense/{expected_reason('sense_request', i)}" for i in sense)
    expected += query_rejections(keys, info) + token_rejections(keys, tails)
    cut = {name: int(WARMUP * len(items)) for name, items in
           (("cmds", cmds), ("sense", sense), ("info", info), ("tails", tails))}

    def flood(warm: bool) -> tuple[Counter[str], Counter[str], dict[str, float]]:
        """Sends the warm-up (or the rest) of each kind, waits until the world counted it all;
        returns the replies (sense, info) and the seconds each step took."""
        sl = {name: slice(None, at) if warm else slice(at, None) for name, at in cut.items()}
        counted = world_stats(session, keys)["rejected_total"]
        t0 = time.monotonic()
        _flood_commands(session, keys, cmds[sl["cmds"]])
        t1 = time.monotonic()
        got_sense = _flood_queries(session, keys, sense[sl["sense"]])
        t2 = time.monotonic()
        got_info = _flood_info(session, keys, info[sl["info"]])
        t3 = time.monotonic()
        after = counted + len(cmds[sl["cmds"]]) + len(sense[sl["sense"]]) + \
            sum(query_rejections(keys, info[sl["info"]]).values())
        assert wait_rejected(session, keys, after)["rejected_total"] == after
        t4 = time.monotonic()
        final = _flood_tokens(session, keys, tails[sl["tails"]], after)
        assert wait_rejected(session, keys, final)["rejected_total"] == final
        return got_sense, got_info, {"puts": t1 - t0, "sense queries": t2 - t1,
                                     "info/stats queries": t3 - t2, "all counted": t4 - t0,
                                     "tokens up and down": time.monotonic() - t4}

    total = sum(expected.values())
    with zenoh.open(session_config("client", connect=[ep])) as session:
        warm_sense, warm_info, _ = flood(warm=True)
        rss0 = rss_mb(proc.popen.pid)
        rest_sense, rest_info, secs = flood(warm=False)
        stats = world_stats(session, keys)
        rss1 = rss_mb(proc.popen.pid)
        assert warm_sense + rest_sense == Counter({"err": QUERIES})  # each answered: an error
        assert warm_info + rest_info == Counter({"err": sum(query_rejections(keys, info).values())})
        short = {k: n - stats["rejected"].get(k, 0) for k, n in expected.items()
                 if stats["rejected"].get(k, 0) != n}
        assert stats["rejected"] == dict(expected), short  # each under the protocol's reason
        assert stats["rejected_total"] == total
        for name in ("commands", "served", "info_answered", "tokens_up", "tokens_down"):
            assert name not in stats["traffic"], name  # nothing hostile was taken
        assert stats["waiting"] == N                  # nothing was taken for a robot
        assert rss1 - rss0 < RSS_BOUND_MB, (rss0, rss1)
        print(f"\nhostile: {TOTAL} payloads: {COMMANDS} command puts, {QUERIES} sense queries, "
              f"{INFO_QUERIES} info/stats queries, {TOKENS} liveliness tokens "
              f"({sum(1 for t in tails if not delivered(keys, t))} nested: never delivered); "
              f"{total} rejections counted: {dict(sorted(expected.items()))}")
        print("hostile: after the warm-up (80%): "
              + ", ".join(f"{k} {v:.1f} s" for k, v in secs.items())
              + f"; world RSS {rss0:.1f} -> {rss1:.1f} MB (+{rss1 - rss0:.1f})")
        _swarm_converges(session, ep, keys, stats["rejected"])


def _swarm_converges(session: zenoh.Session, ep: str, keys: Keys,
                     rejected: dict[str, int]) -> None:
    """Five agents on the flooded world reach one aggregation with every edge within ±5%,
    while an impostor declares their own tokens and drops them (no robot may count as gone)."""
    started = time.monotonic()
    agents = start_agents("hw", range(N), ep)
    try:
        with Watch("client", ep) as watch:
            watch.follow(keys.prefix)
            for a in agents:
                a.wait_for(r"READY agent", timeout=60)
            deadline = time.monotonic() + 20
            while world_stats(session, keys)["alive"] < N:
                assert time.monotonic() < deadline, "the world never saw every agent's token"
            live = session.liveliness()
            impostors = [live.declare_token(keys.alive(i)) for i in range(N)]

            def converged() -> bool:
                if not watch.states or not watch.states[-1].alive.all():
                    return False
                pos = watch.states[-1].pos
                i1, i2 = select_neighbours(pos, SR)
                return (edge_fraction_within(pos, i1, i2, D_U) == 1.0
                        and aggregations(pos, SR, D_U) == 1)
            watch.wait(converged, 40, "the swarm to converge after the flood")
            converged_s = time.monotonic() - started
            for token in impostors:
                token.undeclare()
            marker = live.declare_token(f"{keys.prefix}/alive/marker")  # ordered after them
            marker.undeclare()
            total = sum(rejected.values()) + 2
            stats = wait_rejected(session, keys, total)
            assert stats["rejected"] == dict(Counter(rejected) + Counter({"alive/bad-key": 2}))
            assert (stats["alive"], stats["gone"]) == (N, 0)
            assert stats["traffic"]["tokens_up"] == N and "tokens_down" not in stats["traffic"]
            print(f"hostile: swarm converged {converged_s:.1f} s after its agents started, "
                  f"with an impostor holding every robot's token (dropped after: nothing "
                  f"counted, no robot gone)")
    finally:
        codes = stop_all(agents)
    assert codes == [0] * N


# ------------------------------------------------------------------------------ agent
class FakeWorld:
    """A router session answering the agent's queries: each ``world/info`` query with the next
    of ``info`` (None: ``reply_err``), then with ``valid_info``; every sense query with the
    next hostile reply (every ``err_every``-th with ``reply_err``)."""

    def __init__(self, ep: str, swarm: str, items: list[Hostile], err_every: int,
                 info: list[Hostile | None], valid_info: bytes) -> None:
        self.keys = Keys(swarm)
        self.items = iter(items)
        self.err_every = err_every
        self.info = iter(info)
        self.valid_info = valid_info
        self.info_served: list[Hostile | None] = []
        self.served: list[Hostile | None] = []   # None: answered with reply_err
        self.seqs: list[int] = []
        self.commands: list[Command] = []
        self.mute = False
        self.cond = threading.Condition()
        self.session = zenoh.open(session_config("router", listen=[ep]))
        self._held = [
            self.session.declare_queryable(self.keys.info, self._on_info),
            self.session.declare_queryable(self.keys.sense_all, self._on_sense),
            self.session.declare_subscriber(f"{self.keys.prefix}/cmd/*", self._on_cmd),
        ]

    def _on_info(self, query: zenoh.Query) -> None:
        with self.cond:
            item = next(self.info, "valid")
            if item == "valid":
                query.reply(self.keys.info, self.valid_info)
                return
            self.info_served.append(item)
            if item is None:
                query.reply_err(b"hostile")
            else:
                query.reply(self.keys.info, item.payload)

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


def _refused(message: str, item: Hostile | None) -> str:
    """The reason an agent counts for a hostile reply (None: an error reply)."""
    if item is None:
        return "error-reply"
    reason = expected_reason(message, item)
    return "not-mine" if reason == "id-mismatch" else str(reason)


@pytest.mark.integration
def test_agent_fed_hostile_info_and_sense_replies_holds_still_and_counts_each() -> None:
    """The agent's only inputs are the replies to its own queries: ``world/info`` while it
    waits for the world, then ``sense/<id>`` every tick. It refuses each hostile one, counted
    by reason, takes the one valid ``WorldInfo``, and then holds still on hostile senses."""
    ep, answers, info_answers = endpoint(free_port()), 600, 12
    scenario = load("fig5", ["runtime.agent_rate_hz=200"])
    valid_info = WorldInfo(swarm="ha", scenario=scenario.to_toml(), sr=SR, tick=0.05,
                           speed_limit=1.0, ids=(0,)).encode()
    info: list[Hostile | None] = [None if k % 4 == 3 else item for k, item in
                                  enumerate(generate(11, info_answers, "world_info", [0]))]
    items = list(generate(8, answers, "sense_reply", [0]))
    fake = FakeWorld(ep, "ha", items, err_every=13, info=info, valid_info=valid_info)
    try:
        with Proc(["agent", "--id", "0", "--swarm", "ha", "--connect", ep,
                   "--sense-timeout", "1.0", "--report-timing"]) as agent:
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
    assert fake.info_served == info   # every hostile info reply went out before the valid one
    expected = Counter(_refused("sense_reply", it) for it in fake.served)
    expected += Counter(f"info/{_refused('world_info', it)}" for it in info)
    assert report["rejected"] == dict(expected)
    assert report["answered"] == 0 and "READY agent" not in agent.output
    assert fake.commands and all(c.vel == (0.0, 0.0) for c in fake.commands)  # held still
    print(f"\nagent: {info_answers} hostile info replies, then {len(fake.served)} hostile "
          f"sense replies, all refused: {dict(expected)}")


# ------------------------------------------------------------------------------ figures
def congestion_figures(count: int = 90_000, runs: int = 3) -> None:
    """Prints how many of ``count`` hostile command puts, sent unpaced, a real world counts
    with congestion control DROP (Zenoh's default for puts) and with BLOCK, ``runs`` times.

    The world's count is final once it stays the same for 2 s (polled, query after query).
    """
    keys = Keys("hw")
    items = list(generate(6, count, "command", range(N)))
    for congestion in (zenoh.CongestionControl.DROP, zenoh.CongestionControl.BLOCK):
        for run in range(runs):
            with world_proc() as (_, ep), \
                    zenoh.open(session_config("client", connect=[ep])) as session:
                started = time.monotonic()
                _flood_commands(session, keys, items, congestion)
                put_s = time.monotonic() - started
                counted, since = -1, time.monotonic()
                while time.monotonic() - since < 2.0:
                    now = world_stats(session, keys)["rejected_total"]
                    if now != counted:
                        counted, since = now, time.monotonic()
            print(f"{congestion}: run {run + 1}: {count} puts in {put_s:.2f} s, the world "
                  f"counted {counted}, lost {count - counted}", flush=True)


if __name__ == "__main__":
    congestion_figures(*(int(a) for a in sys.argv[1:3]))
