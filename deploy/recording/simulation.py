"""A batch simulation recorded to MCAP: what ``tfa sim`` writes.

Rules:
1. ``world.batch.simulate`` runs; every recorded ``WorldState`` is written as it comes, as one
   ``world_state`` message on ``Keys("sim").state`` stamped with its world time, so memory
   stays flat however long the run. The metadata: the scenario that ran (with its seed) and the
   run info (source ``sim``, n, dt, ticks, record_every).
2. With a live view (``live`` port) states are paced at wall-clock time, so a viewer sees
   simulated time at real pace; without one, the run goes as fast as it can.
3. Prints nothing: ``on_live`` is told the viewer's URL once it is served.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from deploy.recording.mcap_io import McapRecorder
from protocol.keys import Keys
from protocol.messages import WorldState
from world.batch import simulate, tick_count
from world.scenario import Scenario

#: The swarm name of every batch recording.
SWARM = "sim"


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
                      on_live: Callable[[str], None] | None = None) -> SimRecording:
    """Runs ``scen`` with ``seed`` and records it to ``out`` (see the module rules).

    Args:
        scen: The scenario (its overrides already applied).
        seed: The run seed.
        out: The MCAP file to write.
        record_every: Record one tick in this many (>= 1).
        live: Also serve a live Foxglove view on this localhost port; None: no view.
        progress: Show ``world.batch``'s progress bar.
        on_live: Called with the view's ``ws://`` URL once it is served.
    """
    topic = Keys(SWARM).state
    ticks = tick_count(scen)
    started = time.perf_counter()
    last: list[WorldState] = []
    with McapRecorder(out) as rec:
        rec.scenario(scen.to_toml(), scen.name, seed)
        rec.run_info("sim", SWARM, n=scen.n, dt=scen.scenario.dt, ticks=ticks,
                     record_every=record_every)
        rec.serve_live(live)
        if live is not None and on_live is not None:
            on_live(f"ws://127.0.0.1:{live}")

        def write(state: WorldState) -> None:
            if live is not None:  # a live viewer wants simulated time at wall pace
                ahead = started + state.t - time.perf_counter()
                if ahead > 0:
                    time.sleep(ahead)
            rec.write(topic, "world_state", state.encode(), round(state.t * 1e9))
            last[:] = [state]

        simulate(scen, seed, record_every=record_every, progress=progress, on_state=write,
                 keep_history=False)
        written = rec.count
    return SimRecording(final=last[0], messages=written, ticks=ticks,
                        wall=time.perf_counter() - started)
