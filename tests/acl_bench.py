"""Benchmark (prints figures, asserts nothing timed): the cost of the secure profile's rules.

``python -m tests.acl_bench 20 1000 10000`` starts a real ``tfa router`` per profile and size,
then prints its start-up time (the ACL has 5 rules per robot) and the round trip of a sense
query from a robot session to a world session through it (median and p99 of 500).
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path

import zenoh

from deploy.security.acl import dictionary_text
from deploy.zenoh.config import session_config
from protocol import Keys
from tests.procs import Proc, endpoint, free_port

PASSWORDS = {"world": "w-pass", "robot-0": "r0-pass"}


def measure(profile: str, n: int, users: Path) -> str:
    ep = endpoint(free_port())
    args = ["router", "--listen", ep]
    if profile == "secure":
        args += ["--profile", "secure", "--n", str(n), "--users", str(users)]
    keys = Keys()

    def conf(user: str) -> zenoh.Config:
        if profile == "local":
            return session_config("client", connect=[ep])
        return session_config("client", connect=[ep], profile="secure", user=user,
                              password=PASSWORDS[user])

    t0 = time.monotonic()
    with Proc(args) as router:
        router.wait_for(r"^READY router", 300)
        up = time.monotonic() - t0
        with zenoh.open(conf("world")) as world, zenoh.open(conf("robot-0")) as robot:
            held = world.declare_queryable(keys.sense_all, lambda q: q.reply(q.key_expr, b"x"))
            querier = robot.declare_querier(keys.sense(0), timeout=2.0)
            while not list(querier.get()):  # until the route exists
                pass
            rtt = []
            for _ in range(600):
                t = time.perf_counter()
                assert len(list(querier.get())) == 1
                rtt.append(time.perf_counter() - t)
            del held
        router.stop()
    rtt = sorted(rtt[100:])
    median, p99 = statistics.median(rtt) * 1e6, rtt[int(0.99 * len(rtt))] * 1e6
    return (f"{profile:6} n={n:>6}: router up {up:5.2f} s, sense RTT median {median:5.0f} us, "
            f"p99 {p99:6.0f} us")


def main(sizes: list[int]) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        users = Path(tmp) / "users.txt"
        users.write_text(dictionary_text(PASSWORDS))
        for n in sizes:
            for profile in ("local", "secure"):
                print(measure(profile, n, users), flush=True)


if __name__ == "__main__":
    main([int(a) for a in sys.argv[1:]] or [20, 1000])
