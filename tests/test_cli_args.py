"""Shared flags: every command that takes ``--swarm`` refuses a bad name before it starts."""

from __future__ import annotations

import argparse

import pytest

from deploy.cli import main
from deploy.cli_args import swarm_name


@pytest.mark.parametrize("command", [["world", "fig5"], ["agent", "--id", "0"], ["spawn"],
                                     ["record", "--out", "x.mcap"], ["replay", "x.mcap"],
                                     ["router"]])
def test_bad_swarm_name_is_a_usage_error(command, capsys):
    with pytest.raises(SystemExit) as stop:
        main([*command, "--swarm", "bad/name"])
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert "argument --swarm" in err and "[A-Za-z0-9_-]" in err and "Traceback" not in err


def test_swarm_name_type():
    assert swarm_name("lab-3_a") == "lab-3_a"
    for bad in ("", "a b", "x" * 65, "a/b", "*"):
        with pytest.raises(argparse.ArgumentTypeError):
            swarm_name(bad)
