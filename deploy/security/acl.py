"""Access-control rules of one swarm, as a zenoh ``access_control`` config section.

Rules:
1. Pure: (swarm, n, users) -> a config dict. No I/O, no zenoh import; ``tfa router`` inserts
   the dict into the router's config.
2. Deny by default. Each robot is its own subject (its user name), because the rules name its
   own keys: robot i may query ``sense/i`` (and ``world/info``), put ``cmd/i`` and declare the
   token ``alive/i``, nothing else. It subscribes to nothing, so robots cannot hear each other.
   It is told of the world's ``sense/*`` queryable and ``cmd/*`` subscriber (egress
   declarations only): zenoh's publishers and queriers send nothing without them.
3. The world may do anything under ``tfa/<swarm>/**``; it alone declares the sense queryables
   and publishes the world state. The recorder alone may subscribe to everything, and may only
   query ``world/info``; it can publish nothing.
4. Keys come from ``protocol.keys.Keys``; nothing here spells a key by hand except ``**``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from protocol.keys import Keys, check_robot_id

ALL_MESSAGES = ("put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
                "liveliness_token", "liveliness_query", "declare_liveliness_subscriber")


@dataclass(frozen=True)
class Users:
    """The user names of a swarm's processes (zenoh user/password authentication).

    Args:
        world: The world service's user.
        recorder: The recorder's user.
        robot_prefix: Robot i's user is ``robot_prefix + str(i)``.
    """

    world: str = "world"
    recorder: str = "recorder"
    robot_prefix: str = "robot-"

    def robot(self, robot_id: int) -> str:
        return f"{self.robot_prefix}{check_robot_id(robot_id)}"


def _rule(rule_id: str, messages: list[str], flows: list[str],
          keys: list[str]) -> dict[str, Any]:
    return {"id": rule_id, "messages": messages, "flows": flows, "permission": "allow",
            "key_exprs": keys}


def acl_config(swarm: str, n: int, users: Users = Users(),
               by: str = "usernames") -> dict[str, Any]:
    """The ``access_control`` section for a swarm of robots ``0..n-1``.

    Args:
        swarm: The swarm name.
        n: The number of robots (ids 0..n-1), n >= 0.
        users: The user names.
        by: What identifies a subject: ``usernames`` (user/password authentication) or
            ``cert_common_names`` (mutual TLS; the certificate's CN is the user name).

    Returns:
        A JSON-able dict with ``enabled``, ``default_permission``, ``rules``, ``subjects``
        and ``policies``: 5 rules and 2 policies for the world and recorder, 5 rules, 1 subject
        and 1 policy per robot.
    """
    if isinstance(n, bool) or not isinstance(n, int) or n < 0:
        raise ValueError(f"n must be an int >= 0, got {n!r}")
    if by not in ("usernames", "cert_common_names"):
        raise ValueError(f"by must be usernames or cert_common_names, got {by!r}")
    k = Keys(swarm)
    rules = [
        _rule("world", list(ALL_MESSAGES), ["ingress", "egress"], [k.everything]),
        _rule("recorder-in", ["declare_subscriber", "declare_liveliness_subscriber",
                              "liveliness_query"], ["ingress"], [k.everything]),
        _rule("recorder-query", ["query"], ["ingress"], [k.info]),
        # Egress only: the world's info queryable and its replies reach the recorder. Ingress
        # would let the recorder answer robots' info queries with forged control parameters.
        _rule("recorder-routes", ["reply", "declare_queryable"], ["egress"], [k.info]),
        _rule("recorder-out", ["put", "delete", "liveliness_token"], ["egress"], [k.everything]),
    ]
    subjects = [{"id": "world", by: [users.world]},
                {"id": "recorder", by: [users.recorder]}]
    policies = [{"id": "world", "rules": ["world"], "subjects": ["world"]},
                {"id": "recorder", "rules": ["recorder-in", "recorder-query", "recorder-routes",
                                          "recorder-out"],
                 "subjects": ["recorder"]}]
    for i in range(n):
        r = f"robot-{i}"
        own = [f"{r}-query", f"{r}-put", f"{r}-token", f"{r}-replies", f"{r}-routes"]
        rules += [
            _rule(own[0], ["query"], ["ingress"], [k.sense(i), k.info]),
            _rule(own[1], ["put"], ["ingress"], [k.cmd(i)]),
            _rule(own[2], ["liveliness_token"], ["ingress"], [k.alive(i)]),
            _rule(own[3], ["reply"], ["egress"], [k.sense(i), k.info]),
            # The world's declarations (``sense/*``, ``cmd/*``: a rule key must include the
            # declared key), without which the robot's querier and publisher send nothing.
            _rule(own[4], ["declare_queryable", "declare_subscriber"], ["egress"],
                  [k.sense(i), k.sense_all, k.info, k.cmd(i), k.cmd_all]),
        ]
        subjects.append({"id": r, by: [users.robot(i)]})
        policies.append({"id": r, "rules": own, "subjects": [r]})
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}


def dictionary_text(passwords: dict[str, str]) -> str:
    """The router's user/password dictionary file: one ``user:password`` line per user."""
    for user, password in passwords.items():
        if not user or ":" in user or "\n" in user + password or not password:
            raise ValueError(f"bad user/password for {user!r}")
    return "".join(f"{u}:{p}\n" for u, p in passwords.items())
