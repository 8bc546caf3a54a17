"""Many hosts: every agent in its own network namespace, reaching the router over a veth link.

The same swarm (fig5, ``N`` robots, one seed) runs on fresh namespaces each time. One test runs
it twice, with each agent in its own namespace:

* **clean**: each agent dials the world's router directly at this host's end of its veth;
* **degraded**: each agent dials a delaying relay (``tests.delay_relay``, ``DELAY`` one way in
  each direction) at that same address, and iptables drops ``LOSS`` of the packets in each
  direction of the veth. Where the kernel has netem, netem adds the delay and loss on both
  ends of each veth instead, and agents dial the router directly.

The other test makes two "sites": a namespace each, holding a ``tfa router`` that dials the
world's router over a degraded link, and three agents that dial their site router on the
namespace's loopback, with deploy/README.md's own command lines.

The world, and the test's own watching session, stay in this host's namespace on loopback.
The convergence time is world time from the first state with every robot alive to the start
of the final stretch in which every robot's two neighbour distances are within 5% of d_u (held
for ``WINDOW`` s), as ``world.metrics`` defines it. Every run must converge; the tests print
the times and the agents' sense statistics, and assert nothing about their ratio.

All runs use the ``proportional`` speed model. With the paper's ``constant`` unit speed the
degraded swarm forms the lattice but never settles within 5%: measured over 3 runs of
``python -m tests.test_many_hosts --speed-model constant --limit 45``, its largest neighbour
error over the last 10 s has p50 5.5-5.8% (peaks 12-13%) of d_u, while the clean runs converge
in 3.5-5.5 s.
That is Fig. 3's constant-speed oscillation, amplified by the dead time: each command acts on
positions one round trip old and is held about twice as long as the period it was capped for.

Agents get ``--sense-timeout SENSE_TIMEOUT`` in both runs: the default, half of the 10 Hz
period (50 ms), is shorter than the degraded round trip (>= 100 ms), so with it no sense reply
would ever arrive in time and every robot would hold still.

Skips, with the reason, where the machine cannot make namespaces or lossy links (no root, no
``ip``, no netem and no iptables).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import shlex
import sys
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest

from tests.netns_lab import NetnsLab, netem_available, ns_command, unavailable
from tests.procs import REPO, Proc, free_port, stop_all
from tests.swarm_helpers import Watch, leftovers
from world.metrics import DEFAULT_TOL, frame_metrics, time_to_converge

pytestmark = pytest.mark.integration

N = 6              # robots, one namespace each
SEED = 3
LOSS = 0.05        # drop probability per packet, each direction
DELAY = 0.05       # s, one way, each direction
SENSE_TIMEOUT = 0.4  # s
WINDOW = 3.0       # s of world time the swarm must stay in tolerance
SR, D_U = 20.0, 5.0  # fig5
RUN_LIMIT = 90.0   # s of wall time for a run to converge
SPEED_MODEL = "proportional"  # see the module docstring

#: Second octet of the links' 10.x.k.0/24 subnets, per test process, so that two test runs at
#: once (on one machine) do not give two host interfaces the same address.
OCTET = 20 + os.getpid() % 180
_WHY_NOT = unavailable(OCTET)


@dataclass(frozen=True)
class Run:
    """What one run measured.

    Attributes:
        converged: Convergence time, s of world time after every robot was alive; None if the
            run did not converge within its limit.
        agents: Each agent's ``--report-timing`` summary.
        shaping: How the links were degraded.
        errors: Shape ``(T, 2)``: world time since all alive (s) and the largest neighbour
            error (fraction of d_u) of every state seen.
    """

    converged: float | None
    agents: list[dict[str, Any]]
    shaping: str
    errors: np.ndarray


def _timing(output: str) -> dict[str, Any]:
    for line in output.splitlines():
        if line.startswith("{") and '"answered"' in line:
            return dict(json.loads(line))
    raise AssertionError(f"no timing summary in the agent's output:\n{output}")


class _Converged:
    """Watch predicate: True once the states show convergence held for ``WINDOW`` s."""

    def __init__(self, watch: Watch) -> None:
        self.watch = watch
        self.times: list[float] = []
        self.ok: list[bool] = []
        self.errors: list[float] = []
        self.seen = 0

    def __call__(self) -> bool:
        states = self.watch.states  # called under the watch's lock
        for state in states[self.seen:]:
            if len(state.ids) == N and state.alive.all():
                m = frame_metrics(state.pos, sr=SR, d_u=D_U)
                self.times.append(state.t)
                self.errors.append(m.neighbour_error)
                self.ok.append(bool(m.neighbour_error <= DEFAULT_TOL))
        self.seen = len(states)
        return time_to_converge(self.times, self.ok, WINDOW) is not None


def _run(tag: str, degraded: bool, speed_model: str = SPEED_MODEL,
         limit: float | None = None, sites: int = 0) -> Run:
    """One swarm on fresh namespaces; waits for convergence.

    Args:
        tag: Unique name prefix of the namespaces.
        degraded: Degrade every namespace's link (loss and delay).
        speed_model: The scenario's ``control.speed_model``.
        limit: None fails after ``RUN_LIMIT`` s; a number waits that long and returns
            ``converged=None`` if the swarm did not converge.
        sites: 0 puts each agent in its own namespace, dialling the world's router over its
            link. K > 0 makes K namespaces ("sites"), each with a ``tfa router`` that dials
            the world's router over the site's link; the agents (robot i at site i mod K)
            dial their site's router on the site's own loopback.
    """
    port = free_port()
    swarm = f"mh{tag}"
    with NetnsLab(sites or N, tag, OCTET) as lab:
        netem = degraded and netem_available(lab.links[0])
        shaping = "none"
        if netem:
            lab.shape_netem(DELAY, LOSS)
            shaping = f"netem delay {DELAY * 1e3:.0f} ms + loss {LOSS:.0%} on both veth ends"
        elif degraded:
            lab.drop(LOSS)
            shaping = (f"iptables drop {LOSS:.0%} each way + relay delay {DELAY * 1e3:.0f} ms "
                       "each way")
        relay_needed = degraded and not netem
        listen = [f"tcp/127.0.0.1:{port}"]
        if not relay_needed:
            listen += [f"tcp/{link.host_ip}:{port}" for link in lab.links]
        world = Proc(["world", "fig5", "--n", str(N), "--seed", str(SEED), "--swarm", swarm,
                      "--status-every", "0", "--set", f"control.speed_model={speed_model}",
                      *_repeat("--listen", listen)])
        parts = [world]
        relay: Proc | None = None
        routers: list[Proc] = []
        try:
            world.wait_for(r"^READY world")
            dial = {link.namespace: f"{link.host_ip}:{port}" for link in lab.links}
            if relay_needed:
                relay = Proc([sys.executable, "-m", "tests.delay_relay", "--to",
                              f"127.0.0.1:{port}", "--delay", str(DELAY),
                              *_repeat("--listen", [f"{ln.host_ip}:0" for ln in lab.links])],
                             raw=True)
                parts.append(relay)
                bound = relay.wait_for(r"^READY relay (.*)").group(1).split()
                dial = {link.namespace: b.split("=")[1]
                        for link, b in zip(lab.links, bound, strict=True)}
            tfa = [sys.executable, "-m", "deploy.cli"]
            agent_line = ["agent", "--id", "0", "--connect", "tcp/ROUTER_HOST:7447",
                          "--sense-timeout", str(SENSE_TIMEOUT)]
            if sites:
                router_line, agent_line = _site_lines()
                routers = [Proc(ns_command(link, tfa + _fill(router_line, dial[link.namespace],
                                                                 port)), raw=True)
                           for link in lab.links]
                parts += routers
                for router in routers:
                    router.wait_for(r"^READY router")
                dial = {link.namespace: f"127.0.0.1:{port}" for link in lab.links}
            homes = [lab.links[i % len(lab.links)] for i in range(N)]
            agents = [Proc(ns_command(link, [
                *tfa, *_fill(agent_line, dial[link.namespace], port, robot=i), "--swarm",
                swarm, "--seed", str(SEED), "--report-timing"]), raw=True)
                for i, link in enumerate(homes)]
            parts += agents
            with Watch("client", f"tcp/127.0.0.1:{port}") as watch:
                watch.follow(f"tfa/{swarm}")
                for agent in agents:
                    agent.wait_for(r"READY agent", timeout=60)
                done = _Converged(watch)
                what = f"the {'degraded' if degraded else 'clean'} swarm to converge"
                if limit is None:
                    watch.wait(done, RUN_LIMIT, what)
                else:
                    with contextlib.suppress(AssertionError):
                        watch.wait(done, limit, what)
                with watch.cond:
                    start = done.times[0]
                    converged = time_to_converge(done.times, done.ok, WINDOW)
                    errors = np.column_stack([np.array(done.times) - start, done.errors])
            codes = (stop_all(agents) + stop_all(routers) + stop_all([relay] if relay else [])
                     + stop_all([world]))
            assert codes == [0] * len(codes), [p.output[-2000:] for p in parts]
            timings = [_timing(a.output) for a in agents]
        finally:
            for p in parts:
                if p.popen.poll() is None:
                    p.stop()
    assert leftovers(f":{port}") == []
    return Run(converged=None if converged is None else converged - start, agents=timings,
               shaping=shaping, errors=errors)


def _site_lines() -> tuple[list[str], list[str]]:
    """The ``tfa router`` and ``tfa agent`` lines of deploy/README.md's many-hosts section."""
    text = (REPO / "deploy" / "README.md").read_text(encoding="utf-8")
    part = text.split("\n## Many hosts", 1)[1].split("\n## ", 1)[0]
    lines = [shlex.split(ln) for block in re.findall(r"```bash\n(.*?)```", part, flags=re.S)
             for ln in block.splitlines() if ln.strip()]
    router = next(ln[1:] for ln in lines if ln[:2] == ["tfa", "router"])
    agent = next(ln[1:] for ln in lines if ln[:2] == ["tfa", "agent"])
    assert len(lines) == 2, lines
    return router, agent


def _fill(line: list[str], dial: str, port: int, robot: int | None = None) -> list[str]:
    """A README line for this run: ``ROUTER_HOST:7447`` is ``dial``, the site port is
    ``port`` (free inside a fresh namespace, and marks the processes for ``leftovers``), and
    ``--id`` is ``robot``."""
    out = [a.replace("ROUTER_HOST:7447", dial).replace(":7448", f":{port}") for a in line]
    if robot is not None:
        out[out.index("--id") + 1] = str(robot)
    return out


def _repeat(flag: str, values: list[str]) -> list[str]:
    """``[flag, v0, flag, v1, ...]``."""
    return [a for v in values for a in (flag, v)]


@pytest.mark.skipif(_WHY_NOT is not None, reason=str(_WHY_NOT))
def test_site_routers_relay_a_swarm_over_degraded_links() -> None:
    """Two sites, each a namespace with its own ``tfa router`` and three agents on its
    loopback; each site router reaches the world's router over a degraded link. The router
    and agent lines are deploy/README.md's, run as written but for addresses and ids."""
    run = _run(f"s{os.getpid() % 100000}", degraded=True, sites=2)
    print(f"\nsite routers, degraded: {_describe(run)}")
    assert run.converged is not None
    assert all(a["answered"] > 0 for a in run.agents), run.agents
    assert min(a["latency_ms"]["p50"] for a in run.agents) >= 2 * DELAY * 1e3


@pytest.mark.skipif(_WHY_NOT is not None, reason=str(_WHY_NOT))
def test_swarm_across_namespaces_converges_on_clean_and_degraded_links() -> None:
    tag = f"t{os.getpid() % 100000}"
    clean = _run(tag + "c", degraded=False)
    slow = _run(tag + "d", degraded=True)
    for name, run in (("clean", clean), ("degraded", slow)):
        print(f"\n{name}: {_describe(run)}")
        assert run.converged is not None
        assert all(a["answered"] > 0 for a in run.agents), run.agents
    # The degraded link is really degraded: every agent's median round trip includes the delay.
    assert min(a["latency_ms"]["p50"] for a in slow.agents) >= 2 * DELAY * 1e3


def _describe(run: Run) -> str:
    ticks = sum(a["ticks"] for a in run.agents)
    skipped = sum(a["skipped"] for a in run.agents)
    answered = sum(a["answered"] for a in run.agents)
    rate = np.median([a["answered"] / (a["ticks"] * a["period_s"]) for a in run.agents])
    nominal = np.median([1.0 / a["period_s"] for a in run.agents])
    p50 = np.median([a["latency_ms"]["p50"] for a in run.agents])
    p99 = max(a["latency_ms"]["p99"] for a in run.agents)
    if run.converged is None:
        last = run.errors[run.errors[:, 0] >= run.errors[-1, 0] - 10.0, 1]
        state = (f"never converged; neighbour error over the last 10 s p50 {np.median(last):.1%}"
                 f" max {last.max():.1%}")
    else:
        state = f"converged {run.converged:.1f} s after all alive"
    return (f"[{run.shaping}] {state}; sense replies {rate:.1f}/s per agent (nominal "
            f"{nominal:.1f}); ticks skipped {skipped / ticks:.0%}, timed out "
            f"{1 - answered / (ticks - skipped):.0%} of the rest; sense-to-command p50 "
            f"{p50:.1f} ms, worst agent p99 {p99:.1f} ms")


def main(argv: list[str] | None = None) -> int:
    """Measures clean and degraded runs: ``python -m tests.test_many_hosts --runs 3``."""
    parser = argparse.ArgumentParser(prog="python -m tests.test_many_hosts")
    parser.add_argument("--runs", type=int, default=3, help="runs of each link")
    parser.add_argument("--speed-model", default=SPEED_MODEL,
                        choices=("constant", "proportional"))
    parser.add_argument("--limit", type=float, default=60.0, metavar="SECONDS",
                        help="wall time each run may take to converge")
    args = parser.parse_args(argv)
    if _WHY_NOT is not None:
        print(f"cannot run here: {_WHY_NOT}")
        return 2
    for k in range(args.runs):
        for degraded in (False, True):
            run = _run(f"m{os.getpid() % 10000}{k}{int(degraded)}", degraded,
                       args.speed_model, limit=args.limit)
            print(f"{args.speed_model} {'degraded' if degraded else 'clean   '} #{k}: "
                  f"{_describe(run)}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
