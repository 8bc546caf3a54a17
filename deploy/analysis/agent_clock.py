"""What the agents' own clocks in a recording tell the audit: each agent's period, its holds.

Rules:
1. ``Command.t`` and ``SenseRequest.t`` are one agent's monotonic clock (never compared across
   agents). The period of an agent is the median interval of ``Command.t`` between consecutive
   seqs.
2. A hold. An agent whose sense reply did not come within its timeout publishes a zero command
   with that tick's seq (``agents.process``, rule 3), and the world may still have answered and
   recorded the exchange, late. So a zero command published at least the default sense timeout
   (``DEFAULT_TIMEOUT_FRACTION`` of a period, the period taken at its smallest, ``period /
   slack``) after its request is a hold: counted with the unanswered commands, not judged.
   An agent run with a shorter ``--sense-timeout`` holds sooner, and its holds are judged.
3. Pure: no I/O.
"""

from __future__ import annotations

import itertools

import numpy as np

from agents.timing import DEFAULT_TIMEOUT_FRACTION


def estimate_period(seq_t: list[tuple[int, float]]) -> float | None:
    """Median agent-clock interval between consecutive seqs, s; None with fewer than two."""
    ordered = sorted(seq_t)
    steps = [b[1] - a[1] for a, b in itertools.pairwise(ordered)
             if b[0] == a[0] + 1 and b[1] > a[1]]
    return float(np.median(steps)) if steps else None


def is_hold(vel: tuple[float, float] | np.ndarray, waited: float, period: float,
            slack: float) -> bool:
    """Whether a command is the agent's hold for a reply that came too late (rule 2).

    Args:
        vel: The command, units/s.
        waited: Agent-clock seconds from its request to the command.
        period: The agent's estimated period, s.
        slack: The audit's period slack (>= 1).
    """
    return bool(vel[0] == 0.0 and vel[1] == 0.0
                and waited >= DEFAULT_TIMEOUT_FRACTION * period / slack)
