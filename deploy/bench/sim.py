"""``tfa bench sim``: robot-steps per second of the batch simulator, with a time breakdown.

Rules:
1. A benchmark prints figures; nothing here asserts a speed. It measures ``world.batch.BatchSim``
   exactly as ``tfa sim`` runs it (exact neighbour selection), on both of its paths
   (``batch.kernel``): ``numpy`` (``decide_batch`` on KD-tree candidates) and ``compiled``
   (``world.kernel``, bit for bit the same law), on a dense random aggregation swarm: SR = 20
   and a square box sized so that a robot has on average ``--density`` (20) robots within SR
   (each robot covers π·SR²/density units²). Before timing, one tick of the compiled path is
   run untimed: the first run on a machine compiles the kernel, later ones load numba's cache.
2. The baseline is a literal per-robot Python transcription of the paper: a loop over robots,
   each scanning every robot for those within SR, then ``select_pair`` and ``goal_position``,
   then the constant-speed step. It runs at N = 300, and its commands are checked against the
   batch law on the same state before its speed is reported.
3. Every figure states how it was measured (wall clock, best of ``--repeat``; beside it the
   process CPU time over wall time, which shows threads at work or a busy machine). The timed
   ticks start from a fresh simulator, so they include the first build of the K-nearest lists,
   unless ``--warm K`` runs K untimed ticks first (steady ticks: lists kept from earlier ones).
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from agents.neighbours import select_pair
from agents.tfa import goal_position
from protocol.errors import ConfigError
from world.batch import BatchSim
from world.scenario import Scenario, parse

HELP = "robot-steps/s of the batch simulator at N = 1e3..1e6, vs a per-robot Python baseline"
SR = 20.0
D_U = 5.0
DT = 0.1
PHASES = ("index", "query", "select", "grid", "law", "fallback", "integrate")
SEARCH = PHASES[:-1]
PATHS = ("numpy", "compiled")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--sizes", type=int, nargs="+", default=[1000, 10_000, 100_000],
                        metavar="N", help="swarm sizes (default: 1000 10000 100000)")
    parser.add_argument("--million", action="store_true",
                        help="also N = 1000000 (minutes: the numpy path takes seconds a tick)")
    parser.add_argument("--paths", nargs="+", choices=PATHS, default=list(PATHS),
                        help="the batch.kernel paths to time (default: both)")
    parser.add_argument("--density", type=float, default=20.0,
                        help="mean number of robots within SR of a robot (default 20)")
    parser.add_argument("--steps", type=int, default=None,
                        help="timed ticks per size (default: about 2e6 robot-steps, 2..50)")
    parser.add_argument("--warm", type=int, default=0, metavar="K",
                        help="untimed ticks before the timed ones (default 0: the timed ticks "
                             "include the first build of every list)")
    parser.add_argument("--repeat", type=int, default=3, help="report the best of R runs")
    parser.add_argument("--baseline-n", type=int, default=300, help="N of the Python baseline")
    parser.add_argument("--seed", type=int, default=0)


def bench_scenario(n: int, density: float, kernel: str = "auto") -> Scenario:
    """An aggregation scenario of ``n`` robots, uniform in a square of the given density, on
    the ``batch.kernel`` path ``kernel``."""
    side = math.sqrt(n * math.pi * SR * SR / density)
    return parse(f"""
[scenario]
name = "bench"
mode = "aggregate"
n = {n}
duration = 1000.0
dt = {DT}
[swarm]
sr = {SR}
d_u = {D_U}
box_size = [{side!r}, {side!r}]
[batch]
kernel = "{kernel}"
""", "bench")


def literal_step(pos: np.ndarray, sr: float, d_u: float, v_max: float, dt: float) -> np.ndarray:
    """One tick of the paper, robot by robot, in plain Python loops (the baseline).

    Args:
        pos: Shape ``(n, 2)`` world positions.

    Returns:
        Shape ``(n, 2)``: the commanded velocities.
    """
    n = len(pos)
    vel = np.zeros((n, 2))
    pts = pos.tolist()
    for i in range(n):
        xi, yi = pts[i]
        sensed = []
        for j in range(n):
            if j != i:
                dx, dy = pts[j][0] - xi, pts[j][1] - yi
                if math.hypot(dx, dy) <= sr:
                    sensed.append((dx, dy))
        pair = select_pair(sensed)
        if pair is None:
            continue
        goal = goal_position(sensed[pair[0]], sensed[pair[1]], d_u)
        dist = math.hypot(goal[0], goal[1])
        speed = min(v_max, dist / dt)
        if dist > 0:
            vel[i] = (goal[0] / dist * speed, goal[1] / dist * speed)
    return vel


def _steps_for(n: int, steps: int | None) -> int:
    return steps if steps is not None else int(min(50, max(2, 2_000_000 // n)))


def measure(n: int, density: float, steps: int, repeat: int, seed: int,
            kernel: str = "numpy", warm: int = 0) -> dict[str, float]:
    """Best-of-``repeat`` timing of ``steps`` law ticks at size ``n`` on path ``kernel``, after
    ``warm`` untimed ticks, with the phase split."""
    best: dict[str, float] | None = None
    for _ in range(repeat):
        sim = BatchSim(bench_scenario(n, density, kernel), seed)
        sim.clock = time.perf_counter
        # Without warm ticks the first timed tick builds the K-nearest lists, so the figure
        # includes at least one build (pessimistic when a run is shorter than the interval).
        for _ in range(warm):
            sim.step()
        phases = dict.fromkeys(PHASES, 0.0)
        full = rebuilds = 0
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(steps):
            s0 = time.perf_counter()
            sim.step()
            total = time.perf_counter() - s0
            sec = sim.last_stats.seconds
            for key in SEARCH:
                phases[key] += sec.get(key, 0.0)
            phases["integrate"] += total - sum(sec.get(k, 0.0) for k in SEARCH)
            full += sim.last_stats.full
            rebuilds += sim.last_stats.rebuilt
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        within = int(np.mean([len(sim.sense(i).neighbours) for i in range(min(n, 200))]))
        result = {"n": n, "steps": steps, "wall": wall, "cpu": cpu, "rate": n * steps / wall,
                  "full": full / (n * steps), "rebuilds": rebuilds, "within": within,
                  **phases}
        if best is None or result["rate"] > best["rate"]:
            best = result
    assert best is not None
    return best


def baseline(n: int, density: float, seed: int, repeat: int) -> tuple[float, float]:
    """Robot-steps/s of ``literal_step`` at size ``n``, and its largest disagreement with the
    batch law on the same state (units/s)."""
    sim = BatchSim(bench_scenario(n, density, "numpy"), seed)
    for _ in range(3):
        sim.step()
    v_max = float(sim.scenario.control.v_max)
    best = math.inf
    for _ in range(max(1, repeat)):
        t0 = time.perf_counter()
        vel = literal_step(sim.positions, SR, D_U, v_max, DT)
        best = min(best, time.perf_counter() - t0)
    err = float(np.abs(vel - sim.decide_all().velocity).max())
    return n / best, err


def warm_up(density: float, seed: int) -> float:
    """Seconds of the untimed compiled ticks (one on threads, one without): compiling the
    kernels, or loading them from numba's cache."""
    from world.kernel.scan import PARALLEL_FROM

    t0 = time.perf_counter()
    for n in (PARALLEL_FROM + 1, 100):
        BatchSim(bench_scenario(n, density, "compiled"), seed).step()
    return time.perf_counter() - t0


def run(args: argparse.Namespace) -> int:
    sizes = [*args.sizes, *([1_000_000] if args.million and 1_000_000 not in args.sizes else [])]
    if any(n < 3 for n in sizes) or args.baseline_n < 3:
        raise ConfigError("--sizes and --baseline-n must be >= 3")
    if not (math.isfinite(args.density) and args.density > 0):
        raise ConfigError(f"--density must be > 0, got {args.density}")
    if args.repeat < 1 or (args.steps is not None and args.steps < 1):
        raise ConfigError("--repeat and --steps must be >= 1")
    if args.warm < 0:
        raise ConfigError(f"--warm must be >= 0, got {args.warm}")
    print(f"batch simulator, aggregation, SR = {SR:g}, d_u = {D_U:g}, dt = {DT:g}, uniform "
          f"square at {args.density:g} robots per SR disc; exact selection; best of "
          f"{args.repeat}" + (f"; timed after {args.warm} untimed ticks" if args.warm else ""))
    base_rate, base_err = baseline(args.baseline_n, args.density, args.seed, args.repeat)
    print(f"baseline: literal per-robot Python (loops, select_pair + goal_position), "
          f"N = {args.baseline_n}: {base_rate:,.0f} robot-steps/s; agrees with the batch law to "
          f"{base_err:.1e} units/s")
    if "compiled" in args.paths:
        from agents.kernel.jit import CACHE_OK, threads

        first = warm_up(args.density, args.seed)
        note = "" if CACHE_OK else "; no writable cache: compiled per process"
        print(f"compiled path: numba, {threads()} threads, first ticks {first:.2f} s "
              f"(compile or cache load){note}")
    head = (f"{'N':>9} {'path':>8} {'steps':>5} {'robot-steps/s':>14} {'ns/robot-step':>13} "
            f"{'x base':>7} {'cpu/wall':>8} {'per CPU s':>11} {'in SR':>5} {'full':>6} "
            f"{'rebuilt':>7} "
            + " ".join(f"{p:>9}" for p in PHASES))
    print(head)
    rows: dict[str, list[dict[str, float]]] = {path: [] for path in args.paths}
    for n in sizes:
        for path in args.paths:
            r = measure(n, args.density, _steps_for(n, args.steps), args.repeat, args.seed, path,
                        args.warm)
            rows[path].append(r)
            per = {p: r[p] / r["wall"] * 100 for p in PHASES}
            print(f"{n:>9,} {path:>8} {r['steps']:>5} {r['rate']:>14,.0f} "
                  f"{1e9 / r['rate']:>13,.0f} {r['rate'] / base_rate:>7.0f} "
                  f"{r['cpu'] / r['wall']:>8.2f} {n * r['steps'] / r['cpu']:>11,.0f} "
                  f"{r['within']:>5} {r['full']:>6.1%} "
                  f"{r['rebuilds']:>3}/{r['steps']:<3} "
                  + " ".join(f"{per[p]:>8.1f}%" if r[p] else f"{'-':>9}" for p in PHASES))
    for path, found in rows.items():
        if len(found) >= 2:
            a, b = found[0], found[-1]
            growth = (b["wall"] / b["steps"]) / (a["wall"] / a["steps"])
            nlogn = (b["n"] * math.log(b["n"])) / (a["n"] * math.log(a["n"]))
            print(f"{path}: cost per tick grew {growth:.1f}x from N = {a['n']:,} to {b['n']:,} "
                  f"(N log N: {nlogn:.1f}x, N: {b['n'] / a['n']:.1f}x)")
    if len(rows) == 2 and all(rows.values()):
        ratio = ", ".join(f"N = {c['n']:,}: {c['rate'] / p['rate']:.1f}x"
                          for p, c in zip(rows["numpy"], rows["compiled"], strict=True))
        print(f"compiled over numpy, same run: {ratio}")
    print("cpu/wall = process CPU time over wall time (2 = both cores busy with this run; "
          "below 1 = the machine is busy with others); per CPU s = robot-steps per CPU second")
    print("in SR = mean robots within SR of a robot; full = robot decisions made on the full SR "
          "set (numpy: ties or no certificate; compiled: robots given a new neighbour list, the "
          "others decided on their kept lists, certified); rebuilt = ticks that rebuilt the "
          "K-nearest lists (compiled: ticks where some robot's list was rebuilt)")
    print("phases: index = KD-tree build; query = K-nearest query (K = 24, within SR + SR/8); "
          "select = cached-list scan, pair and certificate; grid = cell list and obstacle "
          "points (compiled: also list slots, and the velocities put back in robot order with "
          "p += v·dt); "
          "law = decide_batch on the pairs (compiled: "
          "lists, ring scan + law); "
          "fallback = K-nearest queries (K doubled) + decide_batch on full SR sets; "
          "integrate = the rest of the tick (obstacles, target, p += v·dt on the numpy path)")
    return 0
