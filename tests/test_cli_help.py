"""Every command's ``--help`` (and every sub-command's) has a description and examples;
``tfa --version``; status lines that never print ``nan``."""

from __future__ import annotations

import argparse
import math
import re
import subprocess
import sys

import pytest
from rich.console import Console

from deploy.cli import COMMANDS, build_parser, main
from deploy.launch.spawn_status import Snapshot, table
from tests.procs import REPO


def _walk(prog: list[str], parser: argparse.ArgumentParser):
    """``(argv, parser)`` of a parser and of every sub-command under it."""
    yield prog, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub_name, sub in action.choices.items():
                yield from _walk([*prog, sub_name], sub)


def _all_helps() -> list[tuple[list[str], argparse.ArgumentParser]]:
    return [pair for name in COMMANDS for pair in _walk([name], build_parser(name)[1])]


@pytest.mark.parametrize(("argv", "parser"), _all_helps(),
                         ids=lambda x: " ".join(x) if isinstance(x, list) else "")
def test_every_help_has_a_description_and_examples(argv: list[str],
                                                   parser: argparse.ArgumentParser) -> None:
    text = parser.format_help()
    assert parser.description and parser.description.strip() in " ".join(text.split())
    examples = text.split("example:\n", 1)
    assert len(examples) == 2, f"tfa {' '.join(argv)} --help has no examples"
    lines = [x.strip() for x in examples[1].splitlines() if x.strip()]
    assert any(x.startswith(f"tfa {' '.join(argv)}") for x in lines), lines


def test_help_runs_through_the_real_command(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_:
        main(["bench", "spawn", "--help"])
    assert exit_.value.code == 0
    out = capsys.readouterr().out
    assert "latency" in out and "example:\n  tfa bench spawn --n 20" in out


def test_version() -> None:
    proc = subprocess.run([sys.executable, "-m", "deploy.cli", "--version"], cwd=REPO,
                          capture_output=True, text=True, timeout=60, check=False)
    assert proc.returncode == 0
    assert re.fullmatch(r"tfa \d+\.\d+\.\d+\S*\n", proc.stdout), proc.stdout


def test_status_never_prints_nan() -> None:
    """The first snapshot of a spawn, before any state or rate is known."""
    snap = Snapshot(wall=0.0, robots_alive=0, n=3, world_t=math.nan, tick_rate=math.nan,
                    state_rate=0.0, cmd_rate_mean=0.0, cmd_rate_min=0.0, formation=math.nan)
    line = snap.line()
    assert "nan" not in line.lower() and "world_t=- ticks/s=-" in line
    console = Console(record=True, width=100)
    console.print(table(snap, "t"))
    assert "nan" not in console.export_text().lower()
    later = Snapshot(wall=2.0, robots_alive=3, n=3, world_t=1.5, tick_rate=20.0,
                     state_rate=10.0, cmd_rate_mean=9.5, cmd_rate_min=9.0, formation=0.5)
    assert "world_t=1.5s ticks/s=20.0" in later.line() and "formation=50%" in later.line()
