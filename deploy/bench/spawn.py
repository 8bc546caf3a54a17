"""``tfa bench spawn``: the process runtime under load, N agent processes against one world.

Rules:
1. A benchmark prints figures; nothing here asserts a target. For each N it launches a real
   swarm (``deploy.launch.launcher``: world, N ``tfa agent`` processes, no recorder), waits
   for every token, lets ``--warmup`` seconds pass, then measures a window of ``--duration``
   seconds.
2. The scenario is ``--scenario`` (default flock20) with ``n = N`` and its start box scaled by
   sqrt(N / n) so the density, hence the sensing load per robot, stays that of the scenario.
3. Figures and how each is measured:
   * latency p50/p99: sense query sent -> command published, pooled over every tick of every
     agent due in the window (each agent's ``--timing`` file, monotonic clock shared by the host);
   * on time: fraction of those ticks whose command left within ``ON_TIME_FRACTION`` of a period
     of the due time (``agents.timing``), skipped ticks counting as late;
   * world queries/s: the world's own ``served`` counter (``Keys.stats``) over the window;
   * RSS, PSS and USS per agent: ``/proc/<pid>/status`` and ``smaps_rollup`` mid-window
     (RSS counts shared library pages in every process; PSS shares them out; USS is private);
   * start-up: from the launch until every agent's liveliness token, s (printed per N as soon
     as that swarm is measured, and in the table);
   * CPU: utime + stime from ``/proc/<pid>/stat`` over the window, world and all agents;
   * bare loop: the platform's timer jitter in the same window, from a separate process running
     only a 10 Hz loop of timed waits (``BASELINE``): what no agent can beat on this machine;
   * CPU per tick: that CPU over the ticks answered in the window, beside the bare
     zenoh-python floor measured right after the swarm stops, with the same N, rate and window
     (``deploy.bench.floor``: a router replying fixed bytes of the mean reply size, and N
     client processes doing get + put), and their ratio ours/floor.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from agents.timing import ON_TIME_FRACTION, on_time_fraction, percentiles
from deploy.bench.floor import cpu_seconds, measure_floor
from deploy.launch.launcher import Launcher
from deploy.launch.part import any_free_port, port_free
from deploy.launch.spec import SwarmSpec
from protocol.errors import ConfigError
from protocol.messages import Command, SenseRequest
from world.scenario import load

HELP = "latency, ticks on time, world queries/s and memory of N agent processes"

#: The platform's own timer jitter, measured alongside: a bare 10 Hz loop of timed Event
#: waits (the agents' wait), printing its lateness figures as JSON.
BASELINE = """
import json, sys, threading, time
period, span, limit = 0.1, float(sys.argv[1]), 0.25 * 0.1
ev, late = threading.Event(), []
t0 = time.monotonic()
for k in range(1, int(span / period)):
    due = t0 + k * period
    ev.wait(max(0.0, due - time.monotonic()))
    late.append(time.monotonic() - due)
late.sort()
ms = lambda q: 1e3 * late[min(len(late) - 1, int(q * len(late)))]
print(json.dumps({"lateness_ms": {"p50": ms(0.5), "p99": ms(0.99), "max": 1e3 * late[-1]},
                  "on_time": sum(x <= limit for x in late) / len(late)}))
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--n", type=int, nargs="+", default=[20, 100, 200], metavar="N",
                        help="numbers of agent processes (default: 20 100 200)")
    parser.add_argument("--duration", type=float, default=10.0, metavar="SECONDS",
                        help="measured window per N (default 10)")
    parser.add_argument("--warmup", type=float, default=3.0, metavar="SECONDS",
                        help="seconds after the last token before measuring (default 3)")
    parser.add_argument("--scenario", default="flock20", help="scenario (default flock20)")
    parser.add_argument("--rate", type=float, default=None, metavar="HZ",
                        help="agent rate (runtime.agent_rate_hz; default: the scenario's)")
    parser.add_argument("--port", type=int, default=None,
                        help="world port (default: a free one)")
    parser.add_argument("--agent-nice", type=int, default=0, metavar="K",
                        help="run agents at niceness +K so the world keeps its CPU (default 0)")
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")


def memory_kib(pid: int) -> dict[str, float]:
    """``rss``, ``pss`` and ``uss`` of a process in KiB (NaN when it is gone)."""
    out = {"rss": math.nan, "pss": math.nan, "uss": math.nan}
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                out["rss"] = float(line.split()[1])
        fields: dict[str, float] = {}
        for line in Path(f"/proc/{pid}/smaps_rollup").read_text().splitlines()[1:]:
            name, _, rest = line.partition(":")
            fields[name] = float(rest.split()[0])
        out["pss"] = fields.get("Pss", math.nan)
        out["uss"] = fields.get("Private_Clean", 0.0) + fields.get("Private_Dirty", 0.0)
    except (OSError, ValueError, IndexError):
        pass
    return out


def _world_served(launcher: Launcher) -> float:
    from world.counters import decode_stats

    assert launcher.session is not None
    for reply in launcher.session.get(launcher.keys.stats, timeout=2.0):
        if reply.ok is not None:
            return float(decode_stats(reply.ok.payload.to_bytes())["traffic"].get("served", 0))
    return math.nan


def _reply_bytes(launcher: Launcher, n: int) -> int:
    """The mean size of the world's sense replies now, over up to 20 robots, bytes."""
    assert launcher.session is not None
    sizes = []
    for i in range(min(n, 20)):
        request = SenseRequest(id=i, seq=1, t=0.0).encode()
        for reply in launcher.session.get(launcher.keys.sense(i), payload=request, timeout=2.0):
            if reply.ok is not None:
                sizes.append(len(reply.ok.payload.to_bytes()))
    if not sizes:
        raise ConfigError("bench spawn: the world answered no sense query")
    return round(sum(sizes) / len(sizes))


def bench_one(n: int, args: argparse.Namespace, workdir: Path) -> dict[str, Any]:
    """Launches, measures and stops one swarm of ``n`` agents; returns its figures."""
    base = load(args.scenario)
    scale = math.sqrt(n / base.n)
    box = [float(base.swarm.box_size[0]) * scale, float(base.swarm.box_size[1]) * scale]
    overrides = [f"scenario.n={n}", f"swarm.box_size={box}"]
    if args.rate is not None:
        overrides.append(f"runtime.agent_rate_hz={args.rate}")
    scen = load(args.scenario, overrides)
    path = workdir / f"bench-{n}.toml"
    path.write_text(scen.to_toml(), encoding="utf-8")
    timing = workdir / f"timing-{n}"
    timing.mkdir()
    port = args.port or any_free_port()
    if not port_free(port):
        raise ConfigError(f"--port {port} is in use")
    logs = workdir / f"logs-{n}"
    logs.mkdir()
    spec = SwarmSpec(scenario=str(path), n=n, port=port, timing_dir=timing, log_dir=logs,
                     stop_timeout=30.0, agent_nice=args.agent_nice)
    t_launch = time.monotonic()
    with Launcher(spec) as launcher:
        startup = time.monotonic() - t_launch
        time.sleep(args.warmup)
        agents = [p for p in launcher.parts if p.name.startswith("agent")]
        world = next(p for p in launcher.parts if p.name == "world")
        served0 = _world_served(launcher)
        since = time.monotonic()
        baseline = subprocess.Popen([sys.executable, "-c", BASELINE, str(args.duration)],
                                    stdout=subprocess.PIPE, text=True)
        cpu0 = [cpu_seconds(p.popen.pid) for p in [world, *agents]]
        time.sleep(args.duration / 2)
        mem = [memory_kib(p.popen.pid) for p in agents]
        time.sleep(args.duration / 2)
        until = time.monotonic()
        served1 = _world_served(launcher)
        served_span = time.monotonic() - since
        cpu1 = [cpu_seconds(p.popen.pid) for p in [world, *agents]]
        load1 = os.getloadavg()[0]
        early = [p.name for p in launcher.exited()]
        base_out, _ = baseline.communicate(timeout=args.duration + 30)
        reply_bytes = _reply_bytes(launcher, n)
    floor_port = any_free_port()
    rate = float(scen.runtime.agent_rate_hz)
    floor = measure_floor(n, rate, args.duration, args.warmup, floor_port,
                          len(SenseRequest(id=n - 1, seq=1 << 20, t=1e4).encode()), reply_bytes,
                          len(Command(id=n - 1, seq=1 << 20, t=1e4, vel=(0.5, 0.5)).encode()))
    base = json.loads(base_out)
    window = until - since
    lateness, latency, periods = [], [], []
    rates = []
    for i in range(n):
        data = json.loads((timing / f"agent-{i}.json").read_text(encoding="utf-8"))
        raw = data["raw"]
        due = np.asarray(raw["due_s"], dtype=np.float64)
        sel = (due >= since) & (due < until)
        late = np.array([np.nan if x is None else x for x in raw["lateness_ms"]])[sel] / 1e3
        lat = np.array([np.nan if x is None else x for x in raw["latency_ms"]])[sel] / 1e3
        lateness.append(late)
        latency.append(lat)
        periods.append(np.full(len(late), data["period_s"]))
        rates.append(data["rate_hz"])
    late_all, lat_all, per_all = (np.concatenate(x) for x in (lateness, latency, periods))
    cpu = np.array(cpu1) - np.array(cpu0)
    rss = np.array([m["rss"] for m in mem]) / 1024
    pss = np.array([m["pss"] for m in mem]) / 1024
    uss = np.array([m["uss"] for m in mem]) / 1024
    codes = launcher.exit_codes
    answered = int(np.isfinite(lat_all).sum())
    ours_ms = 1e3 * float(np.nansum(cpu)) / max(answered, 1)
    return {
        "n": n, "rate_hz": float(scen.runtime.agent_rate_hz), "agent_nice": args.agent_nice,
        "window_s": window,
        "startup_s": startup,
        "ticks": len(lat_all), "answered": answered,
        "latency_ms": percentiles(lat_all[np.isfinite(lat_all)] * 1e3),
        "lateness_ms": percentiles(late_all[np.isfinite(late_all)] * 1e3),
        "on_time": on_time_fraction(late_all, lat_all, per_all),
        "on_time_limit_ms": ON_TIME_FRACTION * 1e3 / float(scen.runtime.agent_rate_hz),
        "agent_rate_hz_sum": float(np.sum(rates)),
        "world_queries_per_s": (served1 - served0) / served_span,
        "rss_mib": {"mean": float(np.nanmean(rss)), "max": float(np.nanmax(rss))},
        "pss_mib": {"mean": float(np.nanmean(pss)), "max": float(np.nanmax(pss))},
        "uss_mib": {"mean": float(np.nanmean(uss)), "max": float(np.nanmax(uss))},
        "cpu_world_pct": float(100 * cpu[0] / window),
        "cpu_agents_pct": float(100 * np.nansum(cpu[1:]) / window),
        "cpu_per_agent_pct": float(100 * np.nanmean(cpu[1:]) / window),
        "cpu_per_tick_ms": ours_ms,
        "cpu_per_tick_world_ms": 1e3 * float(cpu[0]) / max(answered, 1),
        "cpu_per_tick_agent_ms": 1e3 * float(np.nansum(cpu[1:])) / max(answered, 1),
        "floor": floor, "floor_ratio": ours_ms / floor["cpu_per_tick_ms"],
        "baseline_lateness_ms": base["lateness_ms"], "baseline_on_time": base["on_time"],
        "loadavg_1min": load1, "cores": os.cpu_count(),
        "exited_early": early,
        "nonzero_exits": {k: v for k, v in codes.items() if v != 0},
    }


COLUMNS = ("N", "Hz", "lat p50 ms", "lat p99 ms", "late p99 ms", "on time", "queries/s",
           "RSS MiB", "PSS MiB", "USS MiB", "CPU world", "CPU agents", "start s",
           "bare loop late p99", "bare on time", "CPU/tick ms (world+agents)", "floor ms",
           "ours/floor")


def table(results: list[dict[str, Any]]) -> str:
    """The figures as a plain text table (one row per N)."""
    rows = [COLUMNS]
    for r in results:
        rows.append((str(r["n"]), f"{r['rate_hz']:g}", f"{r['latency_ms']['p50']:.2f}",
                     f"{r['latency_ms']['p99']:.2f}", f"{r['lateness_ms']['p99']:.2f}",
                     f"{100 * r['on_time']:.2f}%", f"{r['world_queries_per_s']:.0f}",
                     f"{r['rss_mib']['mean']:.1f}", f"{r['pss_mib']['mean']:.1f}",
                     f"{r['uss_mib']['mean']:.1f}", f"{r['cpu_world_pct']:.0f}%",
                     f"{r['cpu_agents_pct']:.0f}%", f"{r['startup_s']:.1f}",
                     f"{r['baseline_lateness_ms']['p99']:.2f}",
                     f"{100 * r['baseline_on_time']:.2f}%",
                     f"{r['cpu_per_tick_ms']:.3f} ({r['cpu_per_tick_world_ms']:.3f}"
                     f"+{r['cpu_per_tick_agent_ms']:.3f})",
                     f"{r['floor']['cpu_per_tick_ms']:.3f}", f"{r['floor_ratio']:.2f}"))
    widths = [max(len(row[i]) for row in rows) for i in range(len(COLUMNS))]
    lines = ["  ".join(cell.rjust(w) for cell, w in zip(row, widths, strict=True))
             for row in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    if any(n < 1 for n in args.n):
        raise ConfigError("--n values must be >= 1")
    if not args.duration > 0 or args.warmup < 0:
        raise ConfigError("--duration must be > 0 and --warmup >= 0")
    results = []
    with tempfile.TemporaryDirectory(prefix="tfa-bench-spawn-") as tmp:
        for n in args.n:
            if not args.json:
                print(f"bench spawn: N={n}: launching, warm-up {args.warmup:g} s, "
                      f"window {args.duration:g} s", flush=True)
            results.append(bench_one(n, args, Path(tmp)))
            if not args.json:
                print(f"bench spawn: N={n}: start-up {results[-1]['startup_s']:.2f} s "
                      f"(launch until all {n} agents' liveliness tokens)", flush=True)
    if args.json:
        print(json.dumps(results, indent=2))
    else:
        print(table(results))
        print(f"on time: command out within {ON_TIME_FRACTION:g} of a period of the due time; "
              f"RSS counts shared libraries in each process, PSS shares them, USS is private; "
              f"bare loop: a process doing nothing but 10 Hz timed waits, same window.")
        print("CPU/tick: utime+stime of the world and all agents over the window, per "
              "answered tick; floor: after the swarm, a bare zenoh-python router process "
              "replying fixed bytes of the mean reply size and N client processes doing "
              "get + put at the agents' rate, same window length, per answered get "
              "(deploy.bench.floor).")
        for r in results:
            if r["exited_early"] or r["nonzero_exits"]:
                print(f"N={r['n']}: exited early {r['exited_early']}, "
                      f"non-zero exits {r['nonzero_exits']}")
    return 0
