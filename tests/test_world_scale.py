"""``tfa world`` at scale: its threads do not grow with n, and SIGINT during start-up ends it.

Every world here is a real ``tfa world`` router on a free port, read through ``/proc``.
``python -m tests.test_world_scale 100 1000 10000 100000`` prints the figures of README.md
(threads and RSS 5 s after READY, time to READY and to exit after SIGINT, late ticks).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import pytest

from deploy.zenoh.config import session_config
from protocol import SenseRequest
from tests.procs import Proc, endpoint, free_port
from tests.world_contract import ZenohPort

pytestmark = pytest.mark.integration

#: Threads of a world of any size: zenoh's runtime, one per declared callback, the physics loop.
#: (The world of main started one more per robot: 10,012 at n = 10,000.)
MAX_THREADS = 40


def proc_status(pid: int) -> dict[str, str]:
    """``/proc/<pid>/status`` as a dict of stripped values."""
    text = Path(f"/proc/{pid}/status").read_text(encoding="utf-8")
    return {k: v.strip() for k, v in (line.split(":", 1) for line in text.splitlines())}


def test_ten_thousand_bodies_run_on_a_bounded_number_of_threads() -> None:
    ep = endpoint(free_port())
    with Proc(["world", "fig5", "--n", "10000", "--listen", ep, "--status-every", "0"]) as world:
        world.wait_for(r"^READY world swarm=default n=10000 ", timeout=60)
        threads = int(proc_status(world.popen.pid)["Threads"])
        assert threads <= MAX_THREADS, f"{threads} threads for 10,000 bodies"
        with ZenohPort(session_config("client", connect=[ep]), "default", timeout=5) as port:
            reply = port.sense(SenseRequest(id=9999, seq=1, t=0.0))
            assert reply.id == 9999
        assert int(proc_status(world.popen.pid)["Threads"]) <= MAX_THREADS
        assert world.stop() == 0


def test_a_hundred_thousand_body_world_starts_and_stops_promptly() -> None:
    ep = endpoint(free_port())
    args = ["world", "fig5", "--n", "100000", "--listen", ep, "--status-every", "0"]
    with Proc(args) as world:  # SIGINT during start-up (bodies, index, declarations)
        world.wait_for(r"^world: starting swarm=default n=100000$", timeout=60)
        sent = time.monotonic()
        code = world.stop(timeout=10)
        took = time.monotonic() - sent
    # 130: interrupted before READY (the CLI's Ctrl-C code); 0: it became ready just before.
    assert code in (0, 130), world.output
    assert took < 5, f"{took:.1f} s to exit after SIGINT during start-up"
    with Proc(args) as world:  # main's world was not ready after 176 s, nor gone 60 s after SIGINT
        world.wait_for(r"^READY world swarm=default n=100000 ", timeout=30)
        assert int(proc_status(world.popen.pid)["Threads"]) <= MAX_THREADS
        sent = time.monotonic()
        assert world.stop(timeout=10) == 0
        took = time.monotonic() - sent
    assert took < 5, f"{took:.1f} s to exit after SIGINT"


def measure(n: int) -> str:
    """One README row: a ``tfa world fig5 --n n`` with no agents, read 5 s after READY."""
    ep = endpoint(free_port())
    began = time.monotonic()
    with Proc(["world", "fig5", "--n", str(n), "--listen", ep, "--status-every", "0"]) as world:
        world.wait_for(rf"^READY world swarm=default n={n} ", timeout=600)
        ready = time.monotonic() - began
        time.sleep(5.0)  # a measurement window, not a readiness wait
        status = proc_status(world.popen.pid)
        sent = time.monotonic()
        code = world.stop(timeout=120)
        took = time.monotonic() - sent
        final = json.loads(world.wait_for(r"^FINAL world stats=(\{.*\})$").group(1))
    rss = int(status["VmRSS"].split()[0]) / 1024
    return (f"n={n} threads={status['Threads']} rss={rss:.0f}MiB ready={ready:.2f}s "
            f"exit={took:.2f}s code={code} ticks={final['tick']} late={final['late_ticks']}")


if __name__ == "__main__":
    for arg in sys.argv[1:] or ["100", "1000", "10000"]:
        print(measure(int(arg)), flush=True)
