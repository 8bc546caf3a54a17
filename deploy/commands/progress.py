"""Progress lines of long commands (``sim``, ``render``, ``recover``) when stderr is no terminal.

Rules:
1. On a terminal the commands draw a bar (rich); elsewhere (a log, CI) they print one line to
   stderr at most every ``every`` wall seconds (each command's ``PROGRESS_EVERY``).
2. The command says what a line reads (``describe``); this module only keeps the wall clock.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")


def throttled_lines(describe: Callable[[T, float], str], every: float) -> Callable[[T], None]:
    """A progress callback printing ``describe(value, wall seconds so far)`` to stderr, at most
    once per ``every`` wall seconds (the first line after one period)."""
    started = time.monotonic()
    next_line = started + every

    def tick(value: T) -> None:
        nonlocal next_line
        now = time.monotonic()
        if now >= next_line:
            print(describe(value, now - started), file=sys.stderr, flush=True)
            next_line = now + every

    return tick
