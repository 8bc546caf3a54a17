"""What ``tfa spawn`` shows while a swarm runs: a monitor over Zenoh and its rendering.

Rules:
1. ``SwarmMonitor`` subscribes (on a session it is given) to ``Keys.state`` and ``Keys.cmd_all``
   and only counts and keeps the latest ``WorldState`` in its callbacks; everything else is
   computed in ``snapshot()``, on the caller's thread.
2. The formation figure is ``world.metrics``' fraction of TFA neighbour edges within ±5% of d_u,
   over the alive robots of the latest ``WorldState``.
3. Rendering is a rich table on a terminal and one plain line otherwise; a figure not known yet
   (no state, no rate) reads ``-``, never ``nan``. Nothing here starts or stops processes.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import zenoh

from protocol.errors import ProtocolError
from protocol.keys import Keys
from protocol.messages import WorldState
from world.metrics import DEFAULT_TOL, edge_fraction_within, select_neighbours
from world.scenario import Scenario


@dataclass(frozen=True)
class Snapshot:
    """The swarm at one instant (rates over the time since the previous snapshot).

    Attributes:
        wall: Seconds since the monitor started.
        robots_alive: Agents whose liveliness token is present.
        n: Robots of the scenario.
        world_t: World time of the latest state, s (NaN before the first).
        tick_rate: World physics ticks per wall second.
        state_rate: WorldState messages per second.
        cmd_rate_mean: Mean command rate per commanding agent, Hz.
        cmd_rate_min: Smallest command rate among alive agents, Hz.
        formation: Fraction of neighbour edges within ±5% of d_u (NaN without edges).
    """

    wall: float
    robots_alive: int
    n: int
    world_t: float
    tick_rate: float
    state_rate: float
    cmd_rate_mean: float
    cmd_rate_min: float
    formation: float

    def line(self) -> str:
        """One plain status line; a figure not known yet is ``-``, never ``nan``."""
        return (f"t={self.wall:6.1f}s alive={self.robots_alive}/{self.n} "
                f"world_t={_num(self.world_t, 's')} ticks/s={_num(self.tick_rate)} "
                f"states/s={_num(self.state_rate)} cmd_hz mean={_num(self.cmd_rate_mean)} "
                f"min={_num(self.cmd_rate_min)} formation={_pct(self.formation)}")


def _num(x: float, unit: str = "") -> str:
    """``x`` with one decimal, or ``-`` while it is not known (NaN or infinite)."""
    return f"{x:.1f}{unit}" if math.isfinite(x) else "-"


def _pct(x: float) -> str:
    return f"{100 * x:.0f}%" if math.isfinite(x) else "-"


class SwarmMonitor:
    """Counts a swarm's traffic on an open session.

    Args:
        session: An open Zenoh session connected to the swarm.
        keys: The swarm's keys.
        scenario: For d_u, SR and n.
        alive: A callable returning how many agent tokens are present.
    """

    def __init__(self, session: zenoh.Session, keys: Keys, scenario: Scenario,
                 alive: Any) -> None:
        self._keys = keys
        self._d_u = float(scenario.swarm.d_u)
        self._sr = float(scenario.swarm.sr)
        self._params = scenario.params()
        self._target = scenario.geometry().target
        self._n = scenario.n
        self._alive = alive
        self._lock = threading.Lock()
        self._state: WorldState | None = None
        self._states = 0
        self._cmds: dict[str, int] = {}
        self._t0 = time.monotonic()
        self._prev: tuple[float, int, int, dict[str, int]] = (self._t0, 0, 0, {})
        self._subs = [session.declare_subscriber(keys.state, self._on_state),
                      session.declare_subscriber(keys.cmd_all, self._on_cmd)]

    def close(self) -> None:
        """Undeclares the subscribers."""
        for sub in self._subs:
            sub.undeclare()
        self._subs.clear()

    def _on_state(self, sample: zenoh.Sample) -> None:
        try:
            state = WorldState.decode(sample.payload.to_bytes())
        except ProtocolError:
            return
        with self._lock:
            self._state = state
            self._states += 1

    def _on_cmd(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        with self._lock:
            self._cmds[key] = self._cmds.get(key, 0) + 1

    @property
    def state(self) -> WorldState | None:
        """The latest WorldState, or None."""
        with self._lock:
            return self._state

    def snapshot(self) -> Snapshot:
        """The figures since the previous snapshot."""
        now = time.monotonic()
        with self._lock:
            state, states, cmds = self._state, self._states, dict(self._cmds)
        t_prev, tick_prev, states_prev, cmds_prev = self._prev
        tick = -1 if state is None else int(state.tick)
        self._prev = (now, max(tick, 0), states, cmds)
        dt = max(now - t_prev, 1e-9)
        rates = [(c - cmds_prev.get(k, 0)) / dt for k, c in cmds.items()]
        formation = math.nan
        if state is not None and state.alive.any():
            pos = state.pos[np.asarray(state.alive, bool)]
            if len(pos) >= 2:
                i1, i2 = select_neighbours(pos, self._sr, params=self._params,
                                           target=self._target)
                formation = edge_fraction_within(pos, i1, i2, self._d_u, DEFAULT_TOL)
        return Snapshot(
            wall=now - self._t0, robots_alive=int(self._alive()), n=self._n,
            world_t=math.nan if state is None else float(state.t),
            tick_rate=(tick - tick_prev) / dt if state is not None and tick_prev else math.nan,
            state_rate=(states - states_prev) / dt,
            cmd_rate_mean=float(np.mean(rates)) if rates else 0.0,
            cmd_rate_min=float(np.min(rates)) if rates else 0.0,
            formation=formation)


def table(snap: Snapshot, title: str) -> Any:
    """A rich Table of a snapshot."""
    from rich.table import Table

    tab = Table(title=title, show_header=True, header_style="bold")
    tab.add_column("figure")
    tab.add_column("value", justify="right")
    rows = [("elapsed", f"{snap.wall:.1f} s"),
            ("robots alive", f"{snap.robots_alive}/{snap.n}"),
            ("world time", _num(snap.world_t, " s")),
            ("world ticks/s", _num(snap.tick_rate)),
            ("world states/s", _num(snap.state_rate)),
            ("agent commands/s (mean)", _num(snap.cmd_rate_mean)),
            ("agent commands/s (min)", _num(snap.cmd_rate_min)),
            ("edges within ±5% of d_u", _pct(snap.formation))]
    for name, value in rows:
        tab.add_row(name, value)
    return tab
