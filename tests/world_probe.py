"""Benchmark (prints figures, asserts nothing): sense round trip and state timing of a world.

Usage: ``python -m tests.world_probe [--n 20 200] [--queries 2000]``. For each n it starts a
real ``tfa world`` (flock20 with ``--n``) on a free loopback port, then one Zenoh client:
* sends ``--queries`` sequential sense queries (robot ids round robin) and reports the round
  trip (p50, p90, p99, max) in microseconds and the implied queries per second;
* measures the spacing of received WorldState messages against ``1/state_rate_hz``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from deploy.zenoh.config import session_config
from protocol import SenseRequest
from tests.procs import start_world
from tests.world_contract import ZenohPort


def probe(n: int, queries: int) -> dict[str, float]:
    world, ep = start_world("flock20", "probe", n=n)
    with world:
        with ZenohPort(session_config("client", connect=[ep]), "probe") as port:
            port.advance(0.0)
            for i in range(50):  # warm-up
                port.sense(SenseRequest(id=i % n, seq=i, t=0.0))
            rtt = np.empty(queries)
            for q in range(queries):
                t0 = time.perf_counter()
                port.sense(SenseRequest(id=q % n, seq=q + 100, t=0.0))
                rtt[q] = time.perf_counter() - t0
            t_states, ticks = [], []
            s = port.advance(0.0)
            for _ in range(50):
                s = port.advance(0.1)
                t_states.append(time.perf_counter())
                ticks.append(s.tick)
        code = world.stop()
    gaps = np.diff(t_states)
    us = rtt * 1e6
    return {"n": n, "rtt_p50_us": float(np.percentile(us, 50)),
            "rtt_p90_us": float(np.percentile(us, 90)),
            "rtt_p99_us": float(np.percentile(us, 99)), "rtt_max_us": float(us.max()),
            "queries_per_s": float(queries / rtt.sum()),
            "state_gap_mean_ms": float(gaps.mean() * 1e3),
            "state_gap_p99_ms": float(np.percentile(gaps, 99) * 1e3), "exit": code}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, nargs="+", default=[20, 200])
    parser.add_argument("--queries", type=int, default=2000)
    args = parser.parse_args()
    for n in args.n:
        row = probe(n, args.queries)
        print("  ".join(f"{k}={v:.0f}" if isinstance(v, float) else f"{k}={v}"
                        for k, v in row.items()), flush=True)


if __name__ == "__main__":
    main()
