"""Every command that reads a recording turns a tiny or cut file into one line and exit 2.

A file of a few bytes that starts with the MCAP magic passes the magic check; reading its
summary then seeks before the file's start. That must be a ``RecordingError`` (one line, exit
2), never a traceback.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from deploy.cli import main

MAGIC = b"\x89MCAP0\r\n"
COMMANDS = {
    "report": lambda f, out: ["report", str(f)],
    "report --png": lambda f, out: ["report", str(f), "--png", str(out / "x.png")],
    "audit": lambda f, out: ["audit", str(f)],
    "render": lambda f, out: ["render", str(f), "--out", str(out / "x.gif")],
    "replay": lambda f, out: ["replay", str(f)],
}


def run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("size", [8, 9, 16, 20, 28, 36])
@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_a_tiny_file_with_the_mcap_magic_is_one_line_and_exit_2(
        command: str, size: int, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "tiny.mcap"
    path.write_bytes((MAGIC * 8)[:size])
    code, out, err = run(COMMANDS[command](path, tmp_path), capsys)
    assert code == 2, (out, err)
    assert "Traceback" not in out + err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"tfa {command.split()[0]}: error: "), err
    assert str(path) in lines[0]


@settings(max_examples=40, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(tail=st.binary(max_size=64), command=st.sampled_from(sorted(COMMANDS)))
def test_any_short_file_after_the_magic_is_one_line_and_exit_2(
        tail: bytes, command: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "short.mcap"
    path.write_bytes(MAGIC + tail)
    code, out, err = run(COMMANDS[command](path, tmp_path), capsys)
    assert code == 2, (out, err)
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in out + err, err
