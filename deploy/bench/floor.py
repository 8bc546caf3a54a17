"""The bare zenoh-python floor of ``tfa bench spawn``: the same traffic with no work behind it.

Rules:
1. A benchmark part: it measures and prints, it asserts nothing. It runs after the swarm's
   own window, with the same N, rate and window length, on its own port, so the two do not
   share the cores while either is measured.
2. What is measured (``measure_floor``): one process that is a Zenoh **router** (our
   ``deploy.zenoh.config.session_config``, as the world's) declaring one queryable on
   ``floor/sense/*`` that replies the same ``reply_bytes`` bytes to every query; and N
   **client processes** (one session each, as the agents), each doing, at ``rate_hz`` on
   ``t0 + k/rate`` (no jitter, no spread), one ``get`` on ``floor/sense/<i>`` with a
   payload of ``request_bytes`` bytes through a declared querier, then one ``put`` of
   ``command_bytes`` bytes on ``floor/cmd/<i>`` (which the router also subscribes to and
   drops). No msgpack, no numpy, no protocol code in the loop.
3. CPU is utime + stime of the router and of every client from ``/proc/<pid>/stat`` over
   the window, divided by the gets the clients completed in that window (each counts
   answered gets and prints its count on SIGUSR1, at both ends of the window): CPU per
   robot tick.
4. Processes start in their own process group, say ``READY`` on stdout when declared
   (readiness by their line, not by a sleep), and stop on SIGINT; their exit codes are
   returned with the figures.
"""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import time
from typing import Any

from protocol.errors import LaunchError

#: The floor's router: replies fixed bytes to every sense query, drops every command.
ROUTER = """
import signal, sys, threading, zenoh
from deploy.zenoh.config import session_config
port, size = int(sys.argv[1]), int(sys.argv[2])
body = bytes(size)
stop = threading.Event()
signal.signal(signal.SIGINT, lambda *_: stop.set())
with zenoh.open(session_config("router", listen=[f"tcp/127.0.0.1:{port}"])) as s:
    q = s.declare_queryable("floor/sense/*", lambda query: query.reply(query.key_expr, body))
    sub = s.declare_subscriber("floor/cmd/*", lambda sample: None)
    print("READY", flush=True)
    stop.wait()
"""

#: One floor client: get + put at a fixed rate, counting answered gets.
CLIENT = """
import signal, sys, threading, time, zenoh
from deploy.zenoh.config import session_config
port, i, rate, req, cmd = (int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3]),
                           bytes(int(sys.argv[4])), bytes(int(sys.argv[5])))
stop = threading.Event()
signal.signal(signal.SIGINT, lambda *_: stop.set())
period, answered = 1.0 / rate, 0
signal.signal(signal.SIGUSR1, lambda *_: print(answered, flush=True))
with zenoh.open(session_config("client", connect=[f"tcp/127.0.0.1:{port}"])) as s:
    querier = s.declare_querier(f"floor/sense/{i}", timeout=0.5 * period)
    pub = s.declare_publisher(f"floor/cmd/{i}")
    print("READY", flush=True)
    t0, k = time.monotonic(), 0
    while True:
        k += 1
        wait = t0 + k * period - time.monotonic()
        if stop.wait(wait) if wait > 0 else stop.is_set():
            break
        for reply in querier.get(payload=req):
            if reply.ok is not None:
                answered += 1
        pub.put(cmd)
"""

CLK_TCK = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float:
    """utime + stime of a process, s (NaN when it is gone)."""
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / CLK_TCK
    except (OSError, ValueError, IndexError):
        return float("nan")


def _start(code: str, *args: object) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-c", code, *map(str, args)],
                            stdout=subprocess.PIPE, text=True, bufsize=1,
                            start_new_session=True)


def _wait_ready(procs: list[subprocess.Popen[str]], timeout: float) -> None:
    """Blocks until every process printed ``READY``; raises LaunchError otherwise."""
    deadline = time.monotonic() + timeout
    for p in procs:
        assert p.stdout is not None
        ready, _, _ = select.select([p.stdout], [], [], max(0.0, deadline - time.monotonic()))
        line = p.stdout.readline() if ready else ""
        if line.strip() != "READY":
            raise LaunchError(f"bench floor: a process did not get ready (got {line!r})")


def _answered(clients: list[subprocess.Popen[str]]) -> int:
    """The gets the clients answered so far: each prints its count on SIGUSR1."""
    for p in clients:
        p.send_signal(signal.SIGUSR1)
    total = 0
    for p in clients:
        assert p.stdout is not None
        ready, _, _ = select.select([p.stdout], [], [], 10.0)
        line = p.stdout.readline() if ready else ""
        if not line.strip().isdigit():
            raise LaunchError(f"bench floor: a client did not report its count ({line!r})")
        total += int(line)
    return total


def measure_floor(n: int, rate_hz: float, window: float, warmup: float, port: int,
                  request_bytes: int, reply_bytes: int, command_bytes: int) -> dict[str, Any]:
    """Runs the floor of rule 2 for ``n`` clients and returns its figures.

    Args:
        n: Number of client processes.
        rate_hz: Each client's rate, Hz.
        window: Measured window, s.
        warmup: Seconds after readiness before the window.
        port: The router's TCP port on 127.0.0.1.
        request_bytes, reply_bytes, command_bytes: Payload sizes, bytes.

    Returns:
        ``cpu_s`` (router, clients), ``gets`` answered in the window, ``cpu_per_tick_ms`` and
        the exit codes.
    """
    router = _start(ROUTER, port, reply_bytes)
    clients: list[subprocess.Popen[str]] = []
    try:
        _wait_ready([router], 30.0)
        clients = [_start(CLIENT, port, i, rate_hz, request_bytes, command_bytes)
                   for i in range(n)]
        _wait_ready(clients, 60.0 + 0.5 * n)
        time.sleep(warmup)
        cpu0 = [cpu_seconds(p.pid) for p in [router, *clients]]
        gets0 = _answered(clients)
        time.sleep(window)
        cpu1 = [cpu_seconds(p.pid) for p in [router, *clients]]
        gets = _answered(clients) - gets0
    finally:
        for p in [*clients, router]:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGINT)
        codes = []
        for p in [*clients, router]:
            try:
                codes.append(p.wait(30))
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                codes.append(p.wait())
    router_cpu = cpu1[0] - cpu0[0]
    client_cpu = sum(b - a for a, b in zip(cpu0[1:], cpu1[1:], strict=True))
    return {"n": n, "rate_hz": rate_hz, "window_s": window, "gets": gets,
            "reply_bytes": reply_bytes, "request_bytes": request_bytes,
            "cpu_router_s": router_cpu, "cpu_clients_s": client_cpu,
            "cpu_per_tick_ms": 1e3 * (router_cpu + client_cpu) / max(gets, 1),
            "nonzero_exits": [c for c in codes if c != 0]}
