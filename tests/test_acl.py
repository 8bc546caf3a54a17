"""The ``secure`` profile: access rules (pure, ``deploy.security.acl``) and what a real router
enforces.

The integration tests start a real ``tfa router --profile secure``, a real ``tfa world`` and a
real ``tfa agent`` as clients, on a free loopback port, and play the attacker with real Zenoh
sessions logged in as robot 0. A control test runs the same attacks through a router without
rules (profile ``local``) and shows that there they do get through, so the secure tests can
fail.
"""

from __future__ import annotations

import signal
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zenoh

from deploy.security.acl import ALL_MESSAGES, Users, acl_config, dictionary_text
from deploy.zenoh.config import profiles, session_config
from protocol import Command, Keys, SenseReply, WorldInfo, WorldState
from protocol.errors import ConfigError
from tests.procs import Proc, endpoint, free_port
from tests.swarm_helpers import sense_replies, world_stats

SWARM = "acl"
N = 3
PASSWORDS = {"world": "w-secret", "recorder": "r-secret", "robot-0": "zero-secret",
             "robot-1": "one-secret", "robot-2": "two-secret"}
KEYS = Keys(SWARM)

# --------------------------------------------------------------------------- unit: the rules


def _robot_rules(conf: dict, i: int) -> list[dict]:
    policy = next(p for p in conf["policies"] if p["subjects"] == [f"robot-{i}"])
    return [r for r in conf["rules"] if r["id"] in policy["rules"]]


def test_acl_robot_rules_name_only_its_own_keys() -> None:
    conf = acl_config(SWARM, 5)
    assert conf["enabled"] is True and conf["default_permission"] == "deny"
    for i in range(5):
        rules = _robot_rules(conf, i)
        keys = {key for r in rules for key in r["key_exprs"]
                if set(r["messages"]) - {"declare_queryable", "declare_subscriber"}}
        assert keys == {KEYS.sense(i), KEYS.cmd(i), KEYS.alive(i), KEYS.info}
        told = {key for r in rules for key in r["key_exprs"]} - keys  # the world's wildcards
        assert told == {KEYS.sense_all, KEYS.cmd_all}
        assert all(r["flows"] == ["egress"] and set(r["messages"]) <= {
            "declare_queryable", "declare_subscriber"} for r in rules
            if set(r["key_exprs"]) & told)
        ingress = {(m, key) for r in rules if "ingress" in r["flows"]
                   for m in r["messages"] for key in r["key_exprs"]}
        assert ingress == {("query", KEYS.sense(i)), ("query", KEYS.info),
                           ("put", KEYS.cmd(i)), ("liveliness_token", KEYS.alive(i))}
        assert all(r["permission"] == "allow" for r in rules)
        for j in range(5):  # no key of robot i touches a key of robot j
            if j != i:
                for key in keys - {KEYS.info}:
                    for other in (KEYS.sense(j), KEYS.cmd(j), KEYS.alive(j)):
                        assert not zenoh.KeyExpr(key).intersects(zenoh.KeyExpr(other))


def test_acl_world_and_recorder_roles() -> None:
    conf = acl_config(SWARM, 2, Users(world="w", recorder="rec", robot_prefix="bot"))
    subjects = {s["id"]: s["usernames"] for s in conf["subjects"]}
    assert subjects == {"world": ["w"], "recorder": ["rec"], "robot-0": ["bot0"],
                        "robot-1": ["bot1"]}
    rules = {r["id"]: r for r in conf["rules"]}
    assert set(rules["world"]["messages"]) == set(ALL_MESSAGES)
    recorder = [rules[r] for r in next(p for p in conf["policies"]
                                       if p["id"] == "recorder")["rules"]]
    recorder_ingress = {m for r in recorder if "ingress" in r["flows"] for m in r["messages"]
                        if KEYS.everything in r["key_exprs"]}
    assert "put" not in recorder_ingress and "declare_subscriber" in recorder_ingress
    assert len({r["id"] for r in conf["rules"]}) == len(conf["rules"])
    with pytest.raises(ValueError):
        acl_config(SWARM, -1)


def test_dictionary_text_and_its_errors() -> None:
    assert dictionary_text({"a": "x", "b": "y"}) == "a:x\nb:y\n"
    for bad in ({"a:b": "x"}, {"a": ""}, {"a": "x\ny"}):
        with pytest.raises(ValueError):
            dictionary_text(bad)


def test_profiles_and_their_user_errors(tmp_path: Path) -> None:
    assert {"local", "secure"} <= set(profiles())
    local = session_config("client")  # the default profile is today's default config
    assert local.get_json("connect/endpoints") == '["tcp/127.0.0.1:7447"]'
    assert local.get_json("scouting/multicast/enabled") == "false"
    with pytest.raises(ConfigError, match="unknown zenoh profile"):
        session_config("client", profile="nope")
    with pytest.raises(ConfigError, match="--user"):
        session_config("client", profile="secure")
    with pytest.raises(ConfigError, match="tfa router"):
        session_config("router", profile="secure")
    with pytest.raises(ConfigError, match="go together"):
        session_config("client", user="robot-0")
    conf = session_config("client", profile="secure", user="robot-0", password="p")
    assert '"user":"robot-0"' in conf.get_json("transport/auth/usrpwd")


# --------------------------------------------------------------------------- real sessions


def _client(ep: str, user: str | None, password: str | None = None) -> zenoh.Session:
    if user is None:
        return zenoh.open(session_config("client", connect=[ep]))
    return zenoh.open(session_config("client", connect=[ep], profile="secure", user=user,
                                     password=PASSWORDS[user] if password is None else password))


class Inbox:
    """Things a callback receives, with a wait woken by each arrival (never a sleep)."""

    def __init__(self) -> None:
        self.items: list[Any] = []
        self.cond = threading.Condition()

    def add(self, item: Any) -> None:
        with self.cond:
            self.items.append(item)
            self.cond.notify_all()

    def wait(self, predicate: Callable[[list[Any]], bool], timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        with self.cond:
            while not predicate(self.items):
                left = deadline - time.monotonic()
                assert left > 0, f"timed out waiting for {what}; got {len(self.items)} items"
                self.cond.wait(left)


@pytest.fixture(scope="module")
def secure_swarm(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, Path]]:
    """A secure router, a world (client, user world) and agent 2 (client, user robot-2)."""
    tmp = tmp_path_factory.mktemp("acl")
    users = tmp / "users.txt"
    users.write_text(dictionary_text(PASSWORDS))
    for user, password in PASSWORDS.items():
        (tmp / f"{user}.pw").write_text(password + "\n")
    ep = endpoint(free_port())
    secure = ["--profile", "secure", "--connect", ep]
    with Proc(["router", "--profile", "secure", "--swarm", SWARM, "--n", str(N),
               "--users", str(users), "--listen", ep]) as router:
        router.wait_for(r"^READY router profile=secure", 60)
        with Proc(["world", "flock20", "--swarm", SWARM, "--n", str(N), "--mode", "client",
                   *secure, "--user", "world", "--password-file", str(tmp / "world.pw"),
                   "--status-every", "0"]) as world:
            world.wait_for(r"^READY world", 60)
            with Proc(["agent", "--id", "2", "--swarm", SWARM, *secure, "--user", "robot-2",
                       "--password-file", str(tmp / "robot-2.pw")]) as agent:
                yield ep, tmp
                assert agent.stop() == 0, agent.output
            assert world.stop() == 0, world.output
        assert router.stop() == 0, router.output


@pytest.mark.integration
def test_spoofed_command_is_never_applied(secure_swarm: tuple[str, Path]) -> None:
    ep, _ = secure_swarm
    states = Inbox()
    with _client(ep, "recorder") as observer, _client(ep, "robot-0") as attacker, \
            _client(ep, "world") as admin:
        sub = observer.declare_subscriber(
            KEYS.state, lambda s: states.add(WorldState.decode(s.payload.to_bytes())))
        states.wait(lambda xs: len(xs) >= 2, 30, "world states at the recorder")
        before = states.items[-1]
        index = {int(r): k for k, r in enumerate(before.ids)}
        first = world_stats(admin, KEYS)
        start = first["traffic"].get("commands", 0)
        own = attacker.declare_publisher(KEYS.cmd(0))
        spoof = attacker.declare_publisher(KEYS.cmd(1))
        t_spam = time.monotonic()
        for seq in range(40):  # robot 0 drives itself (allowed) and tries to drive robot 1
            own.put(Command(id=0, seq=seq, t=time.monotonic(), vel=(0.5, 0.0)).encode())
            spoof.put(Command(id=1, seq=seq, t=time.monotonic(), vel=(-0.5, 0.0)).encode())
            seen = len(states.items)
            states.wait(lambda xs, k=seen: len(xs) > k, 10, "the next world state")
        after = [s for s in states.items if s.t > before.t]
        del sub
    moved0 = after[-1].pos[index[0]] - before.pos[index[0]]
    assert moved0[0] > 0.05, f"robot 0's own commands were not applied ({moved0})"
    for state in after:  # robot 1 (no agent) never moved and never had a velocity
        assert np.array_equal(state.pos[index[1]], before.pos[index[1]])
        assert not state.vel[index[1]].any()
    assert time.monotonic() - t_spam < 30
    with _client(ep, "world") as admin:
        stats = world_stats(admin, KEYS)
    # Only robot 0's 40 own commands and agent 2's arrived; the 40 spoofs never reached it.
    assert stats["traffic"]["commands"] - start >= 40
    assert stats["rejected_total"] == first["rejected_total"], stats


@pytest.mark.integration
def test_impostor_queryable_gets_no_query(secure_swarm: tuple[str, Path]) -> None:
    ep, _ = secure_swarm
    caught = Inbox()
    with _client(ep, "robot-0") as attacker, _client(ep, "robot-1") as victim:
        def impostor(query: zenoh.Query) -> None:
            caught.add(str(query.key_expr))
            query.reply(query.key_expr, b"forged")
        held = [attacker.declare_queryable(KEYS.sense(1), impostor),
                attacker.declare_queryable(KEYS.info, impostor)]
        # A barrier: the router handled the declarations before this round trip on the link.
        assert len(sense_replies(attacker, KEYS, 0)) == 1
        for _ in range(5):
            replies = sense_replies(victim, KEYS, 1)
            assert len(replies) == 1 and b"forged" not in replies  # the world's answer only
            assert SenseReply.decode(replies[0]).id == 1
            info = [r for r in victim.get(KEYS.info, timeout=3.0) if r.ok is not None]
            assert [r.ok.payload.to_bytes() for r in info] != [b"forged"] and len(info) == 1
        # Robot 0 cannot even ask the world about robot 2.
        assert sense_replies(attacker, KEYS, 2) == []
        del held
    assert caught.items == []


@pytest.mark.integration
def test_recorder_cannot_pose_as_the_world(secure_swarm: tuple[str, Path]) -> None:
    """The recorder may query ``world/info``, but an info queryable of its own (which could
    hand robots forged control parameters) receives no query, from a robot or the world."""
    ep, _ = secure_swarm
    caught = Inbox()
    with _client(ep, "recorder") as attacker, _client(ep, "robot-1") as victim:
        def impostor(query: zenoh.Query) -> None:
            caught.add(str(query.key_expr))
            query.reply(query.key_expr, b"forged")
        held = [attacker.declare_queryable(KEYS.info, impostor),
                attacker.declare_queryable(KEYS.sense(1), impostor)]
        # A barrier: the router handled the declarations before this round trip on the link.
        assert [r for r in attacker.get(KEYS.state, timeout=3.0) if r.ok is not None] == []
        for _ in range(5):
            info = [r.ok.payload.to_bytes() for r in victim.get(KEYS.info, timeout=3.0)
                    if r.ok is not None]
            assert len(info) == 1 and info != [b"forged"], info
            WorldInfo.decode(info[0])
            replies = sense_replies(victim, KEYS, 1)
            assert len(replies) == 1 and SenseReply.decode(replies[0]).id == 1
        assert caught.items == []
        del held


@pytest.mark.integration
def test_robot_hears_nothing_and_cannot_fake_a_token(secure_swarm: tuple[str, Path]) -> None:
    ep, _ = secure_swarm
    heard, recorded, payloads = Inbox(), Inbox(), Inbox()
    with _client(ep, "robot-0") as attacker, _client(ep, "robot-0") as faker, \
            _client(ep, "recorder") as recorder, _client(ep, "robot-1") as robot1:
        held = [attacker.declare_subscriber(KEYS.everything, lambda s: heard.add(s.key_expr)),
                attacker.liveliness().declare_subscriber(KEYS.everything,
                                                          lambda s: heard.add(s.key_expr)),
                recorder.declare_subscriber(KEYS.everything, lambda s: recorded.add(
                    str(s.key_expr))),
                recorder.declare_subscriber(KEYS.everything, lambda s: payloads.add(
                    s.payload.to_bytes()))]
        # Impersonating robot 1 from another session (a session hears its own token locally).
        token = faker.liveliness().declare_token(KEYS.alive(1))
        assert len(sense_replies(attacker, KEYS, 0)) == 1  # barriers
        assert len(sense_replies(faker, KEYS, 0)) == 1
        for key in (KEYS.state, KEYS.served(0), KEYS.cmd(1)):  # posing as the world, robot 1
            faker.put(key, b"forged by robot 0")
        robot1.put(KEYS.cmd(1), Command(id=1, seq=0, t=0.0, vel=(0.0, 0.0)).encode())
        recorded.wait(lambda xs: KEYS.cmd(1) in xs and KEYS.state in xs
                      and KEYS.cmd(2) in xs, 30, "robot 1's command, agent 2's and a state")
        tokens = [str(r.ok.key_expr) for r in recorder.liveliness().get(KEYS.alive_all,
                                                                        timeout=3.0)
                  if r.ok is not None]
        assert tokens == [KEYS.alive(2)]  # the real agent's, not the fake one
        del held, token
    assert heard.items == []
    assert b"forged by robot 0" not in payloads.items


@pytest.mark.integration
def test_wrong_password_or_none_cannot_open_a_session(secure_swarm: tuple[str, Path]) -> None:
    ep, tmp = secure_swarm
    for user, password in (("robot-0", "guess"), ("nobody", "x"), ("robot-0", "one-secret")):
        with pytest.raises(zenoh.ZError):
            _client(ep, user, password)
    with pytest.raises(zenoh.ZError):
        _client(ep, None)  # no credentials at all
    wrong = tmp / "wrong.pw"
    wrong.write_text("guess\n")
    with Proc(["agent", "--id", "0", "--swarm", SWARM, "--profile", "secure", "--connect", ep,
               "--user", "robot-0", "--password-file", str(wrong), "--connect-wait", "0"]) as a:
        assert a.wait(60) == 2, a.output
        assert "cannot open a zenoh session" in a.output


@pytest.mark.integration
def test_without_rules_the_same_attacks_get_through() -> None:
    """Control: through ``tfa router`` with the local profile, the attacks above succeed."""
    ep = endpoint(free_port())
    caught, heard = Inbox(), Inbox()
    with Proc(["router", "--listen", ep]) as router:
        router.wait_for(r"^READY router profile=local listen=" + ep, 60)
        with _client(ep, None) as attacker, _client(ep, None) as victim, \
                _client(ep, None) as world:
            held = [attacker.declare_queryable(KEYS.sense(1), lambda q: (
                        caught.add(1), q.reply(q.key_expr, b"forged"))),
                    attacker.declare_subscriber(KEYS.everything, lambda s: heard.add(1)),
                    world.declare_subscriber(KEYS.cmd_all, lambda s: heard.add(2))]
            replies: list[bytes] = []
            deadline = time.monotonic() + 10
            while not replies and time.monotonic() < deadline:  # until the route exists
                replies = [r.ok.payload.to_bytes() for r in victim.get(KEYS.sense(1),
                                                                       timeout=1.0)
                           if r.ok is not None]
            assert replies == [b"forged"] and caught.items
            attacker.put(KEYS.cmd(1), b"spoof")
            heard.wait(lambda xs: 2 in xs, 10, "the spoofed command at the world")
            victim.put(KEYS.state, b"state")
            heard.wait(lambda xs: 1 in xs, 10, "a state at the attacker")
            del held
        assert router.stop(sig=signal.SIGTERM) == 0, router.output  # SIGTERM: also a clean 0


@pytest.mark.integration
def test_agents_token_comes_and_goes_through_the_rules(secure_swarm: tuple[str, Path]) -> None:
    """A real agent's token and its removal pass the rules (the world tracks deaths by it)."""
    ep, tmp = secure_swarm
    events = Inbox()
    with _client(ep, "recorder") as recorder, _client(ep, "world") as admin:
        held = recorder.liveliness().declare_subscriber(
            KEYS.alive(0), lambda s: events.add(s.kind == zenoh.SampleKind.PUT))
        gone = world_stats(admin, KEYS)["gone"]
        with Proc(["agent", "--id", "0", "--swarm", SWARM, "--profile", "secure",
                   "--connect", ep, "--user", "robot-0", "--password-file",
                   str(tmp / "robot-0.pw")]) as agent:
            agent.wait_for(r"^READY agent id=0", 60)
            events.wait(lambda xs: True in xs, 30, "agent 0's token")
            assert agent.stop() == 0, agent.output
        events.wait(lambda xs: xs[-1] is False, 30, "agent 0's token going away")
        deadline = time.monotonic() + 10
        while world_stats(admin, KEYS)["gone"] <= gone:  # the world saw it too (query per round)
            assert time.monotonic() < deadline, "the world never saw agent 0 go"
        del held
