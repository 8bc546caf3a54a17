"""The batch twin of a ``tfa spawn`` run: every robot on its own agent's clock.

Rules:
1. ``TwinSim`` is a ``world.batch.BatchSim`` (same start positions, obstacles, target, state)
   whose ``step`` models the processes instead of a synchronous tick:

   * the world: physics ticks at ``k·dt``; at each tick every body moves by its latest command
     that has arrived, held unchanged (zero-order hold), clamped to v_max, and zero when that
     command is older than ``runtime.watchdog`` or when none has arrived yet
     (``world.physics.applied_velocity``, as ``world.core.WorldCore.step``);
   * robot i: the agent's ``agents.timing.Schedule.draw(rate, rate_spread, jitter, seed, i)``
     with start 0 (rate, phase and per-tick jitter, drawn exactly as the process draws them);
     a tick due at ``s`` in ``[k·dt, (k+1)·dt)`` senses the positions of physics tick k (the
     world answers from the index of its last tick), decides with ``Params.period`` = its own
     period (``world.sensed``: the world's sense path and sensor model, then ``decide``), and
     its command reaches the world at ``s + batch.delay``;
   * the agent's loop after a tick: ``Schedule.next_index(k + 1, s + delay)``, so a delay above
     a period skips ticks, as the process does, and a tick already due starts at ``s + delay``.

2. Events are served in time order (ties by robot index), so the sensor generator is drawn in
   the order the world would receive the queries. No clock, no I/O: same seed, same bytes.
3. Not modelled: process start-up offsets (all clocks start at t = 0), OS scheduling lateness
   and lost messages; ``batch.delay`` is the one fixed sense-to-command delay.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from numpy.typing import NDArray

from agents.controller import Params
from agents.timing import Schedule
from protocol.errors import SimulationError
from world.batch import BatchSim
from world.physics import applied_velocity
from world.scenario import Scenario
from world.sensed import sensed_velocities
from world.sensing import SpatialIndex


class TwinSim(BatchSim):
    """A batch run with the processes' timing (rule 1).

    Args:
        scenario: The validated scenario (``batch.timing`` is not read here).
        seed: The run seed: start positions, every agent's clock, sensor noise.
        n: Number of robots; defaults to ``scenario.n``.

    Attributes:
        schedules: One ``agents.timing.Schedule`` per robot.
        robot_params: Shape ``(n,)`` list: each robot's ``Params`` (its own period).
        cmd_vel: Shape ``(n, 2)``, the latest command that reached the world, units/s.
        cmd_at: Shape ``(n,)``, when it arrived, s (``-inf``: none yet).
        decisions: Agent ticks run so far (all robots).
        skipped: Agent ticks skipped because a tick overran a period.
    """

    def __init__(self, scenario: Scenario, seed: int, n: int | None = None) -> None:
        super().__init__(scenario, seed, n)
        rt = scenario.runtime
        self.watchdog = float(rt.watchdog)
        self.delay = float(scenario.batch.delay)
        self.schedules = [Schedule.draw(rt.agent_rate_hz, rt.rate_spread, rt.jitter, self.seed,
                                        int(i), 0.0) for i in self.ids]
        self.robot_params: list[Params] = [dataclasses.replace(self.params, period=s.period)
                                           for s in self.schedules]
        self._k = [0] * self.n
        self._due = np.array([s.due(0) for s in self.schedules], dtype=np.float64)
        self.cmd_vel = np.zeros((self.n, 2))
        self.cmd_at = np.full(self.n, -math.inf)
        self._pend_vel = np.zeros((self.n, 2))
        self._pend_at = np.full(self.n, math.inf)
        self.decisions = 0
        self.skipped = 0

    def _agent_tick(self, i: int, s: float, index: SpatialIndex) -> None:
        if self._pend_at[i] <= s:  # the previous command has reached the world by now
            self.cmd_vel[i], self.cmd_at[i] = self._pend_vel[i], self._pend_at[i]
        vel = sensed_velocities(index, [i], self.sr, self.obstacles, self.target, self.sensor,
                                self.sensor_rng, [self.robot_params[i]])[0]
        self._pend_vel[i], self._pend_at[i] = vel, s + self.delay
        sched = self.schedules[i]
        nxt = sched.next_index(self._k[i] + 1, s + self.delay)
        self.skipped += nxt - self._k[i] - 1
        self._k[i] = nxt
        self._due[i] = max(sched.due(nxt), s + self.delay)  # a late tick starts at once
        self.decisions += 1

    def step(self, velocities: NDArray[np.float64] | None = None) -> None:
        """One physics tick of dt: the agent ticks due before its end, then the world's move.

        Args:
            velocities: External commands (as ``BatchSim.step``); None runs the agents.

        Raises:
            SimulationError: on non-finite positions.
        """
        if velocities is not None:
            super().step(velocities)
            return
        end = (self.tick + 1) * self.dt
        index: SpatialIndex | None = None
        while True:
            i = int(np.argmin(self._due))  # the earliest tick; ties: the lowest robot index
            s = float(self._due[i])
            if s >= end:
                break
            if index is None:
                if not np.isfinite(self.positions).all():
                    raise SimulationError(f"tick {self.tick}: non-finite positions, cannot sense")
                index = SpatialIndex(self.positions.copy())
            self._agent_tick(i, s, index)
        arrived = self._pend_at <= end
        self.cmd_vel[arrived] = self._pend_vel[arrived]
        self.cmd_at[arrived] = self._pend_at[arrived]
        self._pend_at[arrived] = math.inf
        self._move(applied_velocity(self.cmd_vel, end - self.cmd_at,
                                    np.ones(self.n, dtype=bool), self.v_max, self.watchdog))


def make_sim(scenario: Scenario, seed: int, n: int | None = None) -> BatchSim:
    """The batch run ``batch.timing`` asks for: ``TwinSim`` for ``"processes"``, else
    ``BatchSim``."""
    if scenario.batch.timing == "processes":
        return TwinSim(scenario, seed, n)
    return BatchSim(scenario, seed, n)
