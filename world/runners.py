"""Which scenario keys each runner applies: a key a runner cannot apply is refused, never ignored.

Rules:
1. Two runners read a scenario. ``"batch"`` is the batch simulator (``tfa sim``, ``tfa sweep``,
   ``tfa reproduce``, ``world.ensemble``); ``"world"`` is the Zenoh world and its processes
   (``tfa world``, ``tfa spawn``, ``tfa bridge ros2``, which share ``world.core``).
2. A key counts as set when its value differs from the schema default. A set key that the
   runner does not apply raises ``ConfigError`` with one line: the key, its value, the runner
   and why. Keys at their default change nothing in either runner, so they pass.
3. What each runner does not apply:

   * batch, ``batch.timing = "sync"``: ``runtime.agent_rate_hz``, ``rate_spread``, ``jitter``
     and ``watchdog`` (every robot decides every physics tick, and never goes stale), and
     ``batch.delay`` (there is no sense-to-command delay in a synchronous tick).
   * batch, ``batch.timing = "processes"``: ``batch.update_fraction`` (the agents' clocks are
     the asynchrony; the two models do not compose).
   * batch, always: ``runtime.state_rate_hz`` (a batch run records every ``--record-every``
     tick) and ``runtime.dead_body`` (no agent dies in a batch run).
   * batch, with a ``[sensor]`` model or ``batch.timing = "processes"``: a ``control.law``
     other than TFA (those paths, ``world.sensed`` and ``world.twin``, run TFA's ``decide``;
     a baseline runs there as processes, ``tfa spawn``).
   * world: every ``[batch]`` key (the processes have their own clocks, ``[runtime]``).

   ``[sensor]`` is applied by both (``world.sensor_model``, the same code and the same seeded
   stream); so are the other tables.
4. ``pick_kernel`` says how the batch simulator computes the law (``batch.kernel``): the
   compiled kernel only where it implements the law and the run is vectorised.
5. ``tick_count`` is how many ticks a run of a duration takes, for every batch runner.
6. Pure: no I/O.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING, Literal

from protocol.errors import ConfigError
from world.scenario.schema import SECTIONS, schema
from world.sensor_model import SensorModel

if TYPE_CHECKING:
    from agents.controller import Params
    from world.scenario import Scenario

Runner = Literal["batch", "world"]
#: Runner -> its name in the messages.
LABELS: dict[str, str] = {
    "batch": "the batch simulator (tfa sim, tfa sweep, tfa reproduce)",
    "world": "the Zenoh world (tfa world, tfa spawn, tfa bridge ros2)",
}
_CLOCK = ("agent_rate_hz", "rate_spread", "jitter", "watchdog")


def _refused(scenario: Scenario, runner: Runner) -> list[tuple[str, str, str]]:
    """``(section, key, why)`` of every key the runner cannot apply, set or not."""
    out: list[tuple[str, str, str]] = []
    if runner == "world":
        why = "the processes keep their own clocks ([runtime]); [batch] is for tfa sim"
        out += [("batch", k, why) for k in schema(SECTIONS["batch"])]
        return out
    if scenario.batch.timing == "sync":
        why = ("with batch.timing = \"sync\" every robot decides every physics tick; set "
               "batch.timing = \"processes\" to model the agents' clocks")
        out += [("runtime", k, why) for k in _CLOCK]
        out.append(("batch", "delay", why))
    else:
        out.append(("batch", "update_fraction",
                    "batch.timing = \"processes\" already models the asynchrony (the agents' "
                    "clocks); the two models do not compose"))
    ideal = not any((scenario.sensor.noise_std, scenario.sensor.dropout,
                     scenario.sensor.compass_bias_deg))
    if scenario.batch.timing != "sync" or not ideal:
        out.append(("control", "law", "with a [sensor] model or batch.timing = \"processes\" "
                    "the batch simulator runs TFA only; run a baseline as processes "
                    "(tfa spawn) or with an ideal sensor and batch.timing = \"sync\""))
    out.append(("runtime", "state_rate_hz",
                "a batch run records every --record-every tick"))
    out.append(("runtime", "dead_body", "no agent dies in a batch run"))
    return out


def check_runner(scenario: Scenario, runner: Runner) -> None:
    """Refuses a scenario that sets a key ``runner`` cannot apply (rule 3).

    Raises:
        ConfigError: one line naming the key, its value, the runner and why.
    """
    for section, name, why in _refused(scenario, runner):
        value = getattr(getattr(scenario, section), name)
        default = schema(SECTIONS[section])[name][1]
        if value != default:
            raise ConfigError(f"{scenario.source}: {section}.{name} = {value!r} cannot be "
                              f"applied by {LABELS[runner]}: {why}")


def pick_kernel(scenario: Scenario, params: Params) -> tuple[str, str]:
    """``(kernel, note)`` for the batch simulator's ``batch.kernel``: the path it takes, and why
    ``"auto"`` took numpy (a law the kernel lacks, or a run that decides robot by robot).

    Raises:
        ConfigError: ``"compiled"`` asked for where the kernel cannot run.
    """
    wanted = scenario.batch.kernel
    if wanted == "numpy":
        return "numpy", ""
    from world.kernel import unsupported

    reason = unsupported(params)
    if scenario.control.law != "tfa":
        reason = f"the compiled kernel is TFA's law, not control.law = {scenario.control.law!r}"
    elif scenario.batch.timing != "sync":
        reason = "the process twin (batch.timing) decides robot by robot with the numpy law"
    elif not SensorModel(**dataclasses.asdict(scenario.sensor)).ideal:
        reason = "a [sensor] model senses robot by robot through the world's own path"
    if reason is None:
        return "compiled", ""
    if wanted == "compiled":
        raise ConfigError(f"{scenario.source}: batch.kernel = 'compiled', but {reason}")
    return "numpy", reason


def tick_count(scenario: Scenario, duration: float | None = None) -> int:
    """Ticks of a run: ``round(duration / dt)`` (duration defaults to ``scenario.duration``)."""
    dur = float(scenario.scenario.duration if duration is None else duration)
    if not (math.isfinite(dur) and dur > 0):
        raise ConfigError(f"duration must be a finite number > 0, got {duration!r}")
    return max(1, round(dur / float(scenario.scenario.dt)))
