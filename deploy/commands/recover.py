"""``tfa recover broken.mcap fixed.mcap``: rebuild a recording cut off by a crash.

FIXED is written as its partial file and replaces an existing FIXED atomically once finished.
Progress goes to stderr: a bar on a terminal, else a line every ``PROGRESS_EVERY`` seconds.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from rich.console import Console
from rich.progress import BarColumn, DownloadColumn, Progress, TextColumn

from deploy.commands.progress import throttled_lines
from deploy.recording.recover import recover

#: Wall seconds between progress lines when stderr is not a terminal.
PROGRESS_EVERY = 5.0

HELP = "rebuild an MCAP recording cut off by a crash (keeps every complete record)"
EXAMPLE = ("  tfa recover run.mcap run-fixed.mcap\n"
           "  tfa recover run.part.mcap run.mcap     # what a killed 'tfa record --out run.mcap' "
           "left\n"
           "  tfa report run-fixed.mcap")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("broken", type=Path, help="the recording to rebuild (left untouched)")
    parser.add_argument("fixed", type=Path,
                        help="the new, complete recording to write (replaced atomically if it "
                             "exists)")


def _ms(ns: int | None) -> str:
    return "-" if ns is None else f"{ns / 1e9:.3f} s"


def run(args: argparse.Namespace) -> int:
    err = Console(stderr=True)
    with Progress(TextColumn("recovering"), BarColumn(), DownloadColumn(), console=err,
                  transient=True, disable=not err.is_terminal) as bar:
        task = bar.add_task("recover", total=None)
        def line(read: tuple[int, int], _wall: float) -> str:
            return (f"tfa recover: {read[0]}/{read[1]} bytes read "
                    f"({100 * read[0] / max(read[1], 1):.0f}%)")

        lines = None if err.is_terminal else throttled_lines(line, PROGRESS_EVERY)

        def tick(done: int, total: int) -> None:
            bar.update(task, completed=done, total=total)
            if lines is not None:
                lines((done, total))

        result = recover(args.broken, args.fixed, progress=tick)
    state = "was complete" if result.complete else "was cut off"
    print(f"{args.broken} {state}: kept {result.messages} messages on {result.channels} "
          f"channels ({result.schemas} schemas, {result.metadata} metadata, "
          f"{result.attachments} attachments), log time {_ms(result.first_log_time)} .. "
          f"{_ms(result.last_log_time)}; read {result.bytes_used} of {result.bytes_total} bytes")
    if result.stop_reason:
        print(f"stopped at: {result.stop_reason}")
    print(f"wrote {args.fixed}")
    return 0
