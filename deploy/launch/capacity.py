"""How many agent processes this machine can hold: a spawn larger than that is refused up front.

Rules:
1. Pure core: ``agent_limit(machine)`` and ``check(n, machine)`` decide from figures; only
   ``this_machine()`` reads ``/proc`` and the process limits.
2. The limits are hard ones, the kind that make a start-up fail half-way: memory (each agent
   is a Python process of about ``AGENT_MIB`` of its own memory, PSS) and threads (each has
   about ``AGENT_THREADS``; Linux counts threads against ``RLIMIT_NPROC`` and
   ``kernel.threads-max``). CPU is not one: too many agents for the cores run late, and the
   status line shows it.
3. The figures are measured (``tfa agent`` on this 2-core machine: PSS 30 MiB, RSS 50 MiB,
   8 threads), with room kept for the world, the recorder and the launcher (``RESERVED_MIB``,
   ``RESERVED_THREADS``). Agents forked by ``deploy.launch.forked`` measure about 10 MiB of
   PSS, but what they share with the forkserver becomes their own as they write it, so the
   unshared figure is kept.
"""

from __future__ import annotations

import os
import resource
from dataclasses import dataclass
from pathlib import Path

from protocol.errors import ConfigError

AGENT_MIB = 30
AGENT_THREADS = 8
RESERVED_MIB = 512
RESERVED_THREADS = 128


@dataclass(frozen=True)
class Machine:
    """What a swarm may still use.

    Attributes:
        mem_available_mib: ``MemAvailable`` of ``/proc/meminfo``, MiB.
        threads_free: Threads this user may still start (the smaller of ``RLIMIT_NPROC`` and
            ``kernel.threads-max``, less the threads already running).
    """

    mem_available_mib: int
    threads_free: int


def agent_limit(machine: Machine) -> tuple[int, str]:
    """The most agents ``machine`` can hold, and the limit that sets it (a phrase)."""
    by_memory = max(0, (machine.mem_available_mib - RESERVED_MIB) // AGENT_MIB)
    by_threads = max(0, (machine.threads_free - RESERVED_THREADS) // AGENT_THREADS)
    if by_memory <= by_threads:
        return by_memory, (f"memory: {machine.mem_available_mib} MiB available, about "
                           f"{AGENT_MIB} MiB per agent process")
    return by_threads, (f"threads: {machine.threads_free} more allowed for this user, about "
                        f"{AGENT_THREADS} per agent process")


def check(n: int, machine: Machine) -> None:
    """Raises ConfigError (one line) when ``n`` agents are more than ``machine`` can hold."""
    limit, why = agent_limit(machine)
    if n > limit:
        raise ConfigError(f"{n} agents are more than this machine can run: at most {limit} "
                          f"(limit: {why}, with {RESERVED_MIB} MiB and {RESERVED_THREADS} "
                          f"threads kept for the world and the rest)")


def this_machine() -> Machine:
    """Reads the figures of ``Machine`` for this process's user."""
    meminfo = Path("/proc/meminfo").read_text(encoding="ascii").splitlines()
    kib = next(int(line.split()[1]) for line in meminfo if line.startswith("MemAvailable:"))
    soft, _ = resource.getrlimit(resource.RLIMIT_NPROC)
    caps = [int(Path("/proc/sys/kernel/threads-max").read_text(encoding="ascii"))]
    if soft != resource.RLIM_INFINITY:
        caps.append(soft)
    return Machine(mem_available_mib=kib // 1024, threads_free=min(caps) - _user_threads())


def _user_threads() -> int:
    """Threads now running under this process's real uid (what RLIMIT_NPROC counts)."""
    uid, total = str(os.getuid()), 0
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = dict(line.split(":", 1) for line in
                          (entry / "status").read_text(encoding="ascii").splitlines())
        except (OSError, ValueError):
            continue  # gone meanwhile, or unreadable
        if fields.get("Uid", "").split()[:1] == [uid]:
            total += int(fields.get("Threads", "0"))
    return total
