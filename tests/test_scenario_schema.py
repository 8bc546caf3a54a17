"""world.scenario: strict parsing, messages that name file and key, overrides, round trip."""

from __future__ import annotations

import pytest

from protocol.errors import ConfigError
from world.scenario import builtin_names, load, parse

GOOD = """
[scenario]
name = "t"
mode = "aggregate"
n = 4
duration = 10.0
dt = 0.1

[swarm]
sr = 20.0
d_u = 5.0
box_size = [10.0, 10.0]
"""


def test_minimal_file_takes_defaults():
    s = parse(GOOD, "t.toml")
    assert s.n == 4 and s.control.speed_model == "constant" and s.target is None
    assert s.params().period == 0.1 and s.params().d_u == 5.0


@pytest.mark.parametrize(("edit", "message"), [
    (GOOD + "\n[control]\nspeed = 1\n", r"t\.toml: unknown key control\.speed"),
    (GOOD.replace("n = 4", "n = 0"), r"t\.toml: scenario\.n must be >= 1"),
    (GOOD.replace("n = 4", 'n = "four"'), r"t\.toml: scenario\.n must be a number"),
    (GOOD.replace("dt = 0.1", ""), r"t\.toml: missing required key scenario\.dt"),
    (GOOD.replace('mode = "aggregate"', 'mode = "flock"'), r"needs a \[target\] table"),
    (GOOD.replace("d_u = 5.0", "d_u = 25.0"), r"swarm\.d_u .* must be less than swarm\.sr"),
    (GOOD + "\n[extra]\nx = 1\n", r"t\.toml: unknown table \[extra\]"),
    (GOOD + "\n[[obstacles]]\ncenter = [1.0]\nradius = 1.0\n", r"obstacles\[0\]\.center"),
    (GOOD + "\n[[obstacles]]\ncenter = [1.0, 2.0]\n",
     r"missing required key obstacles\[0\]\.radius"),
    (GOOD.replace('box_size = [10.0, 10.0]', 'box_size = [10.0, 10.0]\nstart = "positions"'),
     r"needs swarm\.positions"),
    ("[scenario\n", r"t\.toml: not valid TOML"),
])
def test_bad_files_are_refused_with_file_and_key(edit, message):
    with pytest.raises(ConfigError, match=message):
        parse(edit, "t.toml")


def test_overrides_are_validated_like_the_file():
    s = parse(GOOD, "t.toml", ["control.v_max=2.5", "control.speed_model=proportional"])
    assert s.control.v_max == 2.5 and s.control.speed_model == "proportional"
    with pytest.raises(ConfigError, match=r"unknown key control\.vmax"):
        parse(GOOD, "t.toml", ["control.vmax=2"])
    with pytest.raises(ConfigError, match=r"control\.v_max must be > 0"):
        parse(GOOD, "t.toml", ["control.v_max=-2"])
    with pytest.raises(ConfigError, match=r"expected section\.key=value"):
        parse(GOOD, "t.toml", ["v_max"])


def test_to_toml_round_trips():
    s = load("flock20", ["control.v_max=3"])
    again = parse(s.to_toml(), "again.toml")
    assert again.raw == s.raw and again.obstacles == s.obstacles


def test_missing_scenario_names_the_shipped_ones():
    with pytest.raises(ConfigError, match="flock20"):
        load("no-such-scenario")
    with pytest.raises(ConfigError, match="does not exist"):
        load("/nonexistent/x.toml")


def test_flock20_is_shipped():
    assert "flock20" in builtin_names()
