"""A batch simulation recorded to MCAP: what ``tfa sim`` writes.

Rules:
1. ``world.batch.simulate`` runs; every recorded ``WorldState`` is written as it comes, as one
   ``world_state`` message on ``Keys("sim").state``, so memory stays flat however long the run.
   The metadata: the scenario that ran (with its seed) and the run info (source ``sim``, n, dt,
   ticks, record_every, start_unix_ns).
2. Log time is ``start_ns + t`` (world time, ns since the Unix epoch). ``start_ns`` is given
   (``tfa sim --start``; by default the fixed ``DEFAULT_START_NS``), never read from the clock
   unless the caller asks, and chunks close on size or every ``FLUSH_EVERY`` s of log time: the
   same scenario, seed and start give the same file, byte for byte.
3. With a live view (``live`` port) states are paced at wall-clock time, so a viewer sees
   simulated time at real pace (``wait_viewer``: not before a viewer has subscribed); without
   one, the run goes as fast as it can. The port is bound before the output is opened.
4. Prints nothing: ``on_live`` is told the viewer's URL once it is served, ``on_progress`` the
   world time of each recorded state.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from deploy.recording.mcap_io import McapRecorder
from protocol.keys import Keys
from protocol.messages import WorldState
from world.batch import simulate
from world.runners import tick_count
from world.scenario import Scenario

#: The swarm name of every batch recording.
SWARM = "sim"
#: Default start of a run's log time: 2026-01-01T00:00:00Z, ns since the Unix epoch.
DEFAULT_START_NS = 1_767_225_600_000_000_000
#: Seconds of log time between chunk closes.
FLUSH_EVERY = 2.0


@dataclass(frozen=True)
class SimRecording:
    """What was written.

    Attributes:
        final: The last recorded state.
        messages: Messages written (``world_state`` and ``/scene``).
        ticks: Simulated ticks.
        wall: Wall-clock seconds, from opening the file to finishing it.
    """

    final: WorldState
    messages: int
    ticks: int
    wall: float


def record_simulation(scen: Scenario, seed: int, out: str | Path, record_every: int = 1,
                      live: int | None = None, progress: bool = False,
                      on_live: Callable[[str], None] | None = None,
                      start_ns: int = DEFAULT_START_NS, wait_viewer: bool = False,
                      on_progress: Callable[[float], None] | None = None) -> SimRecording:
    """Runs ``scen`` with ``seed`` and records it to ``out`` (see the module rules).

    Args:
        scen: The scenario (its overrides already applied).
        seed: The run seed.
        out: The MCAP file to write (replaced atomically when finished).
        record_every: Record one tick in this many (>= 1).
        live: Also serve a live Foxglove view on this localhost port; None: no view.
        progress: Show ``world.batch``'s progress bar.
        on_live: Called with the view's ``ws://`` URL once it is served.
        start_ns: Log time of world time 0, ns since the Unix epoch.
        wait_viewer: With ``live``, start the run only once a viewer has subscribed.
        on_progress: Called with the world time of each recorded state.
    """
    topic = Keys(SWARM).state
    ticks = tick_count(scen)
    started = time.perf_counter()
    last: list[WorldState] = []
    with McapRecorder(out, flush_every=FLUSH_EVERY, flush_clock="log", live=live) as rec:
        rec.scenario(scen.to_toml(), scen.name, seed)
        rec.run_info("sim", SWARM, n=scen.n, dt=scen.scenario.dt, ticks=ticks,
                     record_every=record_every, start_unix_ns=start_ns)
        if live is not None and on_live is not None:
            on_live(str(rec.live_url))
        if live is not None and wait_viewer:
            rec.live.wait_for_viewer()
        paced_from = time.perf_counter()

        def write(state: WorldState) -> None:
            if live is not None:  # a live viewer wants simulated time at wall pace
                ahead = paced_from + state.t - time.perf_counter()
                if ahead > 0:
                    time.sleep(ahead)
            rec.write(topic, "world_state", state.encode(), start_ns + round(state.t * 1e9))
            last[:] = [state]
            if on_progress is not None:
                on_progress(state.t)

        simulate(scen, seed, record_every=record_every, progress=progress, on_state=write,
                 keep_history=False)
        written = rec.count
    return SimRecording(final=last[0], messages=written, ticks=ticks,
                        wall=time.perf_counter() - started)
