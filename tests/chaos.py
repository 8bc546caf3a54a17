"""A chaos soak over ``tfa spawn``: seeded faults, then invariants checked on the recording.

``python -m tests.chaos --minutes M [--seed S] [--n N]`` runs a recorded ``tfa spawn fig5
--profile secure`` (a ``tfa router`` with passwords and access rules, every other part its
client) with ``--on-agent-exit restart --snapshot`` for M minutes and injects, at seeded random
times, one fault per slot of ``GAP`` seconds after a warm-up:

* ``agent-kill``: SIGKILL a random agent (spawn restarts it, same id);
* ``agent-stop``: SIGSTOP a random agent for ``STOP_S`` s, past the world's watchdog, then
  SIGCONT;
* ``world-kill``: SIGKILL the world (spawn restarts it from its snapshot, agents resume);
* ``router-kill``: SIGKILL the router (spawn restarts it on the same endpoint with the same
  credentials; the world, the recorder, the agents and spawn's own session reconnect);
* ``drop``: under root with iptables, drop 5% of the swarm port's loopback packets (the
  clients' traffic to the router) for ``DROP_S`` s (else skipped, and the reason printed).

Invariants, checked and printed: spawn exits 0 and the world and the router never stop but
for our kills; after each router restart spawn sees the world's and every agent's liveliness
token arrive again; after each fault the swarm re-forms (edges within ±5% of d_u,
``frame_metrics``, at least ``FORM`` of them, all robots alive) within ``REFORM_S`` s of the
fault's end (a router kill's end: the new router's ``READY``); the recording (recovered with
``tfa recover`` if it was not finished) has no gap between world states longer than 1 s but
the world's own downtime after a world kill and the router's after a router kill (the recorder
is the router's client: while it is gone nothing reaches the recorder, though the world ticks
on); no process of the swarm is left.
``tests/test_chaos.py`` runs a short version (each fault once) in the default test run.
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import os
import random
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from deploy.recording.mcap_io import iter_messages
from protocol import WorldState
from protocol.errors import RecordingError
from tests.procs import Proc, free_port
from tests.swarm_helpers import leftovers, pid_of
from world.metrics import frame_metrics
from world.scenario import load

WARMUP_S = 14.0   # s before the first fault: the swarm forms
GAP = 10.0        # s per fault slot
STOP_S = 1.5      # s an agent is frozen (the watchdog is 0.5 s)
DROP_S = 4.0      # s of 5% packet loss
REFORM_S = 8.0    # s within which the survivors must re-form after a fault's end
FORM = 0.8        # fraction of edges within ±5% of d_u that counts as formed
KINDS = ("agent-kill", "agent-stop", "world-kill", "router-kill", "drop")
KILLS = ("world-kill", "router-kill")  # faults whose downtime is a gap in the recording


@dataclass
class Fault:
    """One injected fault: its kind, target, and wall-clock start and end (s since epoch)."""

    kind: str
    target: str
    start: float
    end: float = 0.0
    note: str = ""


@dataclass
class Result:
    """What a soak did and found."""

    faults: list[Fault] = field(default_factory=list)
    checks: list[tuple[str, bool, str]] = field(default_factory=list)
    began: float = 0.0  # wall clock of READY spawn, s since epoch

    @property
    def ok(self) -> bool:
        return all(passed for _, passed, _ in self.checks)

    def report(self) -> str:
        lines = ["faults:"]
        lines += [f"  {f.kind:<10} {f.target:<10} at {f.start - self.began:6.1f} s for "
                  f"{f.end - f.start:5.2f} s"
                  f"{'  ' + f.note if f.note else ''}" for f in self.faults]
        lines.append("invariants:")
        lines += [f"  [{'ok' if passed else 'FAIL'}] {name}: {detail}"
                  for name, passed, detail in self.checks]
        return "\n".join(lines)


def can_drop() -> str:
    """Why packet drop cannot run here, or '' when it can (root and iptables)."""
    if os.geteuid() != 0:
        return "not root"
    if shutil.which("iptables") is None:
        return "no iptables"
    probe = subprocess.run(["iptables", "-L", "INPUT", "-n"], capture_output=True, text=True,
                           check=False)
    return "" if probe.returncode == 0 else f"iptables unusable: {probe.stderr.strip()[:80]}"


def _drop_rule(op: str, port: int) -> list[str]:
    return ["iptables", op, "INPUT", "-i", "lo", "-p", "tcp", "--dport", str(port), "-m",
            "statistic", "--mode", "random", "--probability", "0.05", "-j", "DROP"]


def schedule(seconds: float, seed: int, drop: bool, every_kind: bool) -> list[tuple[float, str]]:
    """(offset s after start, kind) of each fault: one per slot of ``GAP`` s (shorter when
    ``every_kind`` needs them: each kind once first) after the warm-up, at a seeded random
    point of the slot's first quarter."""
    rng = random.Random(seed)
    kinds = [k for k in KINDS if drop or k != "drop"]
    span = seconds - WARMUP_S - REFORM_S
    count = max(int(span // GAP), len(kinds) if every_kind else 1)
    gap = span / count  # GAP, or shorter to fit every kind in a short soak
    first = rng.sample(kinds, len(kinds)) if every_kind else []
    chosen = (first + [rng.choice(kinds) for _ in range(count)])[:count]
    return [(WARMUP_S + k * gap + rng.uniform(0, gap / 4), kind)
            for k, kind in enumerate(chosen)]


def inject(kind: str, spawn: Proc, marker: str, port: int, n: int,
           rng: random.Random) -> Fault:
    """Does one fault and waits for its end (the process back, the rule gone)."""
    if kind in ("agent-kill", "agent-stop"):
        rid = rng.randrange(n)
        pid = pid_of(marker, f"agent --id {rid} ")
        fault = Fault(kind, f"agent {rid}", time.time())
        if kind == "agent-kill":
            mark = spawn.mark()
            os.kill(pid, signal.SIGKILL)
            spawn.wait_for(rf"^spawn: agent {rid} restarted with the same id", 30, since=mark)
        else:
            os.kill(pid, signal.SIGSTOP)
            try:
                time.sleep(STOP_S)  # the fault's length, not a readiness wait
            finally:
                os.kill(pid, signal.SIGCONT)
    elif kind == "world-kill":
        fault = Fault(kind, "world", time.time())
        mark = spawn.mark()
        os.kill(pid_of(marker, "deploy.child world "), signal.SIGKILL)
        spawn.wait_for(r"^spawn: world restarted from ", 60, since=mark)
    elif kind == "router-kill":
        fault = Fault(kind, "router", time.time())
        mark = spawn.mark()
        os.kill(pid_of(marker, "deploy.child router "), signal.SIGKILL)
        spawn.wait_for(r"^spawn: router restarted on ", 60, since=mark)
        fault.end = time.time()
        try:
            back = spawn.wait_for(r"^spawn: router: the world and \d+ agents are back, "
                                  r"([\d.]+) s", REFORM_S, since=mark)
            fault.note = f"clients back {back.group(1)} s after the restart"
        except AssertionError:
            fault.note = f"clients not back within {REFORM_S:g} s"
        return fault
    else:
        fault = Fault(kind, f"port {port}", time.time())
        subprocess.run(_drop_rule("-I", port), check=True)
        try:
            time.sleep(DROP_S)  # the fault's length
        finally:
            subprocess.run(_drop_rule("-D", port), check=True)
    fault.end = time.time()
    return fault


def readable(out: Path) -> Path:
    """The recording, or a copy rebuilt by ``tfa recover`` when it cannot be read as is."""
    try:
        sum(1 for _ in iter_messages(out, ["world_state"]))
        return out
    except RecordingError:
        fixed = out.with_suffix(".recovered.mcap")
        with Proc(["recover", str(out), str(fixed)]) as rec:
            assert rec.wait(120) == 0, rec.output
        return fixed


def check(result: Result, out: Path, code: int, spawn: Proc, marker: str, n: int) -> None:
    """Adds the invariants' verdicts to ``result``."""
    checks = result.checks
    kills = {kind: [f for f in result.faults if f.kind == kind] for kind in KILLS}
    exits = {kind: spawn.output.count(f"spawn: {kind.split('-')[0]} exited") for kind in KILLS}
    checks.append(("spawn exits 0, the world and the router stop only when we kill them",
                   code == 0 and all(exits[k] == len(kills[k]) for k in KILLS)
                   and "stopping everything" not in spawn.output,
                   f"exit {code}; " + ", ".join(f"{k.split('-')[0]} exits {exits[k]}, kills "
                                                f"{len(kills[k])}" for k in KILLS)))
    backs = re.findall(r"^spawn: router: the world and (\d+) agents are back, ([\d.]+) s",
                       spawn.output, re.MULTILINE)
    checks.append(("after each router restart the world and every agent are back",
                   len(backs) == len(kills["router-kill"]) and all(int(k) == n for k, _ in backs),
                   f"{len(backs)} of {len(kills['router-kill'])} restarts: tokens back after "
                   + (", ".join(f"{t} s" for _, t in backs) or "-")))
    path = readable(out)
    states = [(m.log_time / 1e9, WorldState.decode(m.data))
              for m in iter_messages(path, ["world_state"])]
    gaps = [(a, b) for (a, _), (b, _) in itertools.pairwise(states) if b - a > 1.0]
    own = {kind: [(a, b) for a, b in gaps if any(k.start - 1.0 <= a <= k.end
                                                 for k in kills[kind])] for kind in KILLS}
    others = [g for g in gaps if not any(g in own[kind] for kind in KILLS)]
    checks.append(("no gap > 1 s in the recording but the world's or the router's own downtime",
                   not others, f"{len(states)} states in {path.name}; "
                   + "; ".join(f"{kind.split('-')[0]} downtime "
                               + (", ".join(f"{b - a:.2f} s" for a, b in own[kind]) or "none")
                               for kind in KILLS)
                   + (f"; other gaps {[(round(a, 2), round(b - a, 2)) for a, b in others]}"
                      if others else "")))
    scen = load("fig5")
    sr, d_u = float(scen.swarm.sr), float(scen.swarm.d_u)
    times = []
    for fault in result.faults:
        formed = next((t for t, s in states if t >= fault.end and len(s.ids) == n
                       and s.alive.all()
                       and frame_metrics(s.pos, sr=sr, d_u=d_u).edges_within >= FORM), None)
        times.append(None if formed is None else formed - fault.end)
    late = [f"{f.kind} {f.target}" for f, t in zip(result.faults, times, strict=True)
            if t is None or t > REFORM_S]
    checks.append((f"re-formed (>= {FORM:.0%} of edges within 5% of d_u) within {REFORM_S:g} s "
                   "of each fault's end", not late,
                   ", ".join("never" if t is None else f"{t:.1f} s" for t in times)
                   + (f"; late: {late}" if late else "")))
    left = leftovers(marker)
    checks.append(("no process left behind", not left, f"{len(left)} left"))


def run(seconds: float, seed: int = 1, n: int = 5, every_kind: bool = False,
        folder: Path | None = None) -> Result:
    """Runs one soak of ``seconds`` and returns its faults and verdicts."""
    folder = Path(tempfile.mkdtemp(prefix="tfa-chaos-")) if folder is None else folder
    port, out, snap = free_port(), folder / "chaos.mcap", folder / "world.snap.toml"
    marker = f"127.0.0.1:{port}"
    why_not = can_drop()
    result = Result()
    rng = random.Random(seed + 1)
    plan = schedule(seconds, seed, not why_not, every_kind)
    args = ["spawn", "fig5", "--n", str(n), "--seed", str(seed), "--port", str(port),
            "--profile", "secure",
            "--duration", str(seconds + 60), "--on-agent-exit", "restart",
            "--snapshot", str(snap), "--record", str(out)]
    with Proc(args) as spawn:
        spawn.wait_for(rf"READY spawn n={n}", 60)
        began = time.monotonic()
        result.began = time.time()
        for offset, kind in plan:
            wait = began + offset - time.monotonic()
            if wait > 0:
                time.sleep(wait)  # the seeded schedule, not a readiness wait
            result.faults.append(inject(kind, spawn, marker, port, n, rng))
        # the last re-form window: to the soak's end, and at least REFORM_S after a late fault
        time.sleep(max(REFORM_S, began + seconds - time.monotonic()))
        code = spawn.stop(timeout=60)
    if why_not:
        result.faults.append(Fault("drop", "-", time.time(), time.time(),
                                   f"skipped: {why_not}"))
    real = [f for f in result.faults if not f.note.startswith("skipped")]
    result.faults, skipped = real, [f for f in result.faults if f not in real]
    check(result, out, code, spawn, marker, n)
    result.faults += skipped
    with contextlib.suppress(OSError):
        if result.ok:
            shutil.rmtree(folder)
        else:  # kept to look into: the recording, the snapshot and spawn's own output
            (folder / "spawn.log").write_text(spawn.output + "\n", encoding="utf-8")
            result.checks.append(("(evidence kept)", True, str(folder)))
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tests.chaos", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--n", type=int, default=5)
    args = parser.parse_args(argv)
    # Started in the background (``cmd &``), a process inherits SIGINT ignored, and so would
    # spawn and every part: the soak's final SIGINT would be lost. Its children get the default.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    if not args.minutes * 60 >= WARMUP_S + len(KINDS) * GAP + REFORM_S:
        print(f"--minutes must give at least {WARMUP_S + len(KINDS) * GAP + REFORM_S:g} s",
              file=sys.stderr)
        return 2
    result = run(args.minutes * 60, args.seed, args.n, every_kind=True)
    print(result.report())
    return 0 if result.ok else 1


if __name__ == "__main__":
    sys.exit(main())
