"""An agent's own clock: when each tick is due, and how well the ticks kept time.

Rules:
1. Deterministic: every draw (rate, initial phase, per-tick jitter) comes from one generator
   seeded with ``(seed, robot_id)``, so a run's schedule is reproducible; the wall clock is never
   read here (times come in as arguments, seconds on a monotonic clock).
2. No drift: tick ``k`` is due at ``start + phase + k * period + jitter_k``, computed from ``k``,
   never by adding periods to the previous wake-up.
3. Knows nothing of Zenoh, the world or the control law; ``agents.process`` is the only user
   of the schedule.
4. The jitter is drawn ``JITTER_BLOCK`` ticks at a time: numpy gives the same numbers for
   one draw of k as for k draws of one, and a tick then costs a list's ``pop``, not a call
   into numpy's generator (cold, as an agent's tick is, that call is tens of µs).

Definitions used in every timing report:

* lateness: how long after its due time a tick started (the scheduler's wake-up delay), s.
* latency: sense-to-command, from sending the sense query to publishing the command, s.
* on time: the tick got a sense reply and its command was out within ``ON_TIME_FRACTION`` of a
  period after the tick was due (lateness + latency). Skipped ticks (the loop fell more than a
  period behind) and ticks without a reply are not on time.
"""

from __future__ import annotations

import math
from array import array
from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: Sense timeout as a fraction of the agent's period when none is given (``agents.process``;
#: the audit reads it to tell a hold from a command, ``deploy.analysis.agent_clock``).
DEFAULT_TIMEOUT_FRACTION = 0.5
#: A tick is on time when its command leaves within this fraction of a period of its due time.
ON_TIME_FRACTION = 0.25
#: Ticks a ``TickLog`` keeps by default: 7.3 h at 10 Hz, about 6.5 MB.
TICK_CAPACITY = 1 << 18
#: Jitter draws made at once (rule 4).
JITTER_BLOCK = 64


@dataclass
class Schedule:
    """The tick times of one agent.

    Args:
        rate_hz: The agent's own rate (already spread), Hz.
        jitter: Per-tick jitter as a fraction of the period; tick k is delayed by
            ``U[0, jitter) * period``.
        start: Monotonic time (s) the schedule counts from.
        phase: Initial offset in ``[0, period)``, s.
        rng: The generator that draws the per-tick jitter.
    """

    rate_hz: float
    jitter: float
    start: float
    phase: float
    rng: np.random.Generator = field(repr=False)
    _drawn: list[float] = field(default_factory=list, repr=False)  # next draw last (rule 4)

    @classmethod
    def draw(cls, base_rate_hz: float, rate_spread: float, jitter: float, seed: int,
             robot_id: int, start: float) -> Schedule:
        """Draws an agent's rate and phase.

        Args:
            base_rate_hz: The scenario's ``runtime.agent_rate_hz``.
            rate_spread: Relative spread: the rate is ``base * (1 + U[-spread, spread])``.
            jitter: Fraction of the period, in ``[0, 1)``.
            seed: The run seed.
            robot_id: The robot id; with the seed it picks the generator.
            start: Monotonic time (s) to count from.

        Raises:
            ValueError: for a non-positive rate or a spread or jitter outside ``[0, 1)``.
        """
        if not (math.isfinite(base_rate_hz) and base_rate_hz > 0):
            raise ValueError(f"agent rate must be > 0 Hz, got {base_rate_hz!r}")
        if not 0 <= rate_spread < 1 or not 0 <= jitter < 1:
            raise ValueError("rate_spread and jitter must be in [0, 1)")
        rng = np.random.default_rng([int(seed), int(robot_id)])
        rate = base_rate_hz * (1.0 + rate_spread * (2.0 * rng.random() - 1.0))
        phase = rng.random() / rate
        return cls(rate_hz=rate, jitter=jitter, start=start, phase=phase, rng=rng)

    @property
    def period(self) -> float:
        """The control period, s."""
        return 1.0 / self.rate_hz

    def nominal(self, k: int) -> float:
        """Due time of tick ``k`` without jitter, s (monotonic)."""
        return self.start + self.phase + k * self.period

    def due(self, k: int) -> float:
        """Due time of tick ``k`` with a fresh jitter draw, s (monotonic); call once per tick."""
        if not self._drawn:
            self._drawn = self.rng.random(JITTER_BLOCK)[::-1].tolist()
        return self.nominal(k) + self.jitter * self.period * self._drawn.pop()

    def next_index(self, k: int, now: float) -> int:
        """The first tick index ``>= k`` whose nominal time is not already a period past."""
        if now - self.nominal(k) <= self.period:
            return k
        return max(k, math.floor((now - self.start - self.phase) / self.period))


@dataclass
class TickLog:
    """Per-tick timing of one agent, kept in compact arrays (25 bytes a tick).

    Memory is bounded for runs of any length: once ``capacity`` ticks are held, the oldest half
    is dropped and counted in ``dropped`` (summaries then cover the ticks still held, and say
    how many were dropped).

    Attributes:
        period: The agent's period, s.
        capacity: The most ticks held (>= 2).
        dropped: Ticks dropped so far, oldest first.
        due: Due time of each tick, s (monotonic, comparable across processes of one host).
        lateness: Start minus due time, s (NaN for a skipped tick).
        latency: Sense-to-command time, s (NaN when the world did not answer or when skipped).
        ran: 1 for a tick that ran, 0 for one skipped because the loop fell a period behind.
    """

    period: float
    capacity: int = TICK_CAPACITY
    dropped: int = 0
    due: array[float] = field(default_factory=lambda: array("d"))
    lateness: array[float] = field(default_factory=lambda: array("d"))
    latency: array[float] = field(default_factory=lambda: array("d"))
    ran: array[int] = field(default_factory=lambda: array("b"))

    def __post_init__(self) -> None:
        if self.capacity < 2:
            raise ValueError(f"capacity must be >= 2 ticks, got {self.capacity}")

    def _make_room(self) -> None:
        if len(self.due) >= self.capacity:
            half = len(self.due) // 2
            for column in (self.due, self.lateness, self.latency, self.ran):
                del column[:half]
            self.dropped += half

    def add(self, due: float, started: float, commanded: float, answered: bool) -> None:
        """Logs one tick that ran (times in s, monotonic)."""
        self._make_room()
        self.due.append(due)
        self.lateness.append(max(0.0, started - due))
        self.latency.append(commanded - started if answered else math.nan)
        self.ran.append(1)

    def skip(self, due: float) -> None:
        """Logs one tick that was skipped (due at ``due``, s)."""
        self._make_room()
        self.due.append(due)
        self.lateness.append(math.nan)
        self.latency.append(math.nan)
        self.ran.append(0)

    def summary(self, since: float = -math.inf, until: float = math.inf,
                raw: bool = False) -> dict[str, Any]:
        """Summary of the ticks due in ``[since, until)``.

        Args:
            since: Monotonic time (s) of the first tick to count.
            until: Monotonic time (s) past the last tick to count.
            raw: Also return the per-tick arrays (ms; None where NaN), for pooling agents.

        Returns:
            A JSON-ready dict: counts (``ticks`` includes skipped ones), ``latency_ms`` and
            ``lateness_ms`` p50/p99/max, ``on_time`` fraction, ``period_s``, and
            ``dropped``: ticks no longer held (the oldest), whatever their due time.
        """
        due = np.array(self.due, dtype=np.float64)
        late = np.array(self.lateness, dtype=np.float64)
        lat = np.array(self.latency, dtype=np.float64)
        ran = np.array(self.ran, dtype=bool)
        sel = (due >= since) & (due < until)
        due, late, lat, ran = due[sel], late[sel], lat[sel], ran[sel]
        out: dict[str, Any] = {
            "period_s": self.period,
            "dropped": self.dropped,
            "ticks": len(due),
            "answered": int(np.isfinite(lat).sum()),
            "skipped": int((~ran).sum()),
            "on_time": on_time_fraction(late, lat, self.period),
            "latency_ms": percentiles(lat[np.isfinite(lat)] * 1e3),
            "lateness_ms": percentiles(late[ran] * 1e3),
        }
        if raw:
            out["raw"] = {"due_s": due.tolist(), "lateness_ms": _listed(late * 1e3),
                          "latency_ms": _listed(lat * 1e3)}
        return out


def on_time_fraction(lateness: np.ndarray, latency: np.ndarray,
                     period: float | np.ndarray) -> float:
    """Fraction of ticks on time (see the module docstring); NaN entries count as not on time.

    Args:
        lateness: Shape ``(t,)``, s.
        latency: Shape ``(t,)``, s; NaN where no command followed a reply.
        period: The period, s (scalar, or shape ``(t,)``).
    """
    if len(lateness) == 0:
        return math.nan
    total = np.where(np.isfinite(latency) & np.isfinite(lateness), lateness + latency, np.inf)
    return float(np.mean(total <= ON_TIME_FRACTION * np.asarray(period)))


def _listed(values: np.ndarray) -> list[float | None]:
    return [x if math.isfinite(x) else None for x in values.tolist()]


def percentiles(values: np.ndarray) -> dict[str, float]:
    """``{"p50", "p99", "max"}`` of a 1-D array (NaN for an empty one)."""
    vals = np.asarray(values, dtype=np.float64)
    if vals.size == 0:
        return {"p50": math.nan, "p99": math.nan, "max": math.nan}
    p50, p99 = np.percentile(vals, [50.0, 99.0])
    return {"p50": float(p50), "p99": float(p99), "max": float(vals.max())}
