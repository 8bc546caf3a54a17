"""``tfa spawn --profile secure|tls`` and ``deploy.security.credentials``: real processes, free
ports.

The two integration tests run the ``tfa spawn`` lines of ``deploy/README.md`` (section "One
command"), on a free port: the whole swarm must exit 0, its recording must hold all 3 robots
alive and commanding, and while it runs a session without credentials (secure) or without a
certificate (tls) cannot open, while one with the recorder's identity can and hears the world.
Afterwards nothing with the swarm's endpoint is running and the temporary folder is gone.
"""

from __future__ import annotations

import os
import re
import shlex
import stat
import threading
from pathlib import Path

import pytest
import zenoh

from deploy.cli import main
from deploy.launch.launcher import Launcher, SwarmSpec
from deploy.recording.mcap_io import iter_messages
from deploy.security.acl import Users
from deploy.security.credentials import USERS_FILE, Credentials, missing_certs
from deploy.zenoh.config import read_password, session_config
from protocol import Command, Keys, SenseExchange, WorldState
from protocol.errors import ConfigError, LaunchError
from tests.procs import REPO, Proc, free_port
from tests.swarm_helpers import leftovers

README = REPO / "deploy" / "README.md"


def readme_spawn_lines() -> dict[str, list[str]]:
    """``profile -> tfa spawn arguments`` of the README's "One command" section."""
    text = README.read_text(encoding="utf-8")
    part = re.split(r"^## ", text, flags=re.M)
    section = next(p for p in part if p.startswith("One command"))
    block = re.findall(r"```bash\n(.*?)```", section, flags=re.S)[0]
    lines = [shlex.split(ln)[1:] for ln in block.splitlines() if ln.startswith("tfa spawn")]
    return {args[args.index("--profile") + 1]: args for args in lines}


def test_the_readme_spawns_both_profiles() -> None:
    lines = readme_spawn_lines()
    assert set(lines) == {"secure", "tls"}
    for args in lines.values():
        assert args[:6] == ["spawn", "fig5", "--n", "3", "--duration", "8"], args
        assert "--record" in args and args[args.index("--port") + 1] == "7447"


def _creds_args(creds: Credentials) -> str:
    return " ".join(creds.router_args() + creds.client_args("robot-0"))


def test_secure_credentials_are_fresh_private_and_never_on_a_command_line() -> None:
    users = Users()
    first, second = Credentials("secure", 3), Credentials("secure", 3)
    first.create()
    second.create()
    try:
        assert first.folder is not None and first.temporary
        assert stat.S_IMODE(first.folder.stat().st_mode) == 0o700
        names = ["world", "recorder", "robot-0", "robot-1", "robot-2"]
        lines = (first.folder / USERS_FILE).read_text().splitlines()
        assert [ln.split(":")[0] for ln in lines] == names
        passwords = dict(ln.split(":", 1) for ln in lines)
        for name in names:
            pw = first.folder / f"{name}.pw"
            assert stat.S_IMODE(pw.stat().st_mode) == 0o600
            assert read_password(pw) == passwords[name] and len(passwords[name]) >= 32
            assert passwords[name] not in _creds_args(first)
        assert stat.S_IMODE((first.folder / USERS_FILE).stat().st_mode) == 0o600
        assert len(set(passwords.values())) == len(names)  # one each, not shared
        assert second.folder is not None
        other = dict(ln.split(":", 1) for ln in
                     (second.folder / USERS_FILE).read_text().splitlines())
        assert not set(other.values()) & set(passwords.values())  # fresh every time
        handed = Path(first.client_args(users.robot(1))[-1])  # robot 1's own folder
        assert handed.parent != first.folder and os.listdir(handed.parent) == ["robot-1.pw"]
        assert read_password(handed) == passwords["robot-1"]
        assert stat.S_IMODE(handed.parent.stat().st_mode) == 0o700
    finally:
        first.remove()
        second.remove()
    assert first.folder is not None and not first.folder.exists()


def test_a_named_secrets_folder_is_kept_and_never_overwritten(tmp_path: Path) -> None:
    kept = tmp_path / "secrets"
    creds = Credentials("secure", 2, secrets_dir=kept)
    creds.create()
    creds.remove()
    assert not creds.temporary and (kept / "robot-1.pw").is_file()
    assert stat.S_IMODE(kept.stat().st_mode) == 0o700
    before = (kept / USERS_FILE).read_text()
    with pytest.raises(ConfigError, match=r"would overwrite users\.txt"):
        Credentials("secure", 2, secrets_dir=kept).create()
    assert (kept / USERS_FILE).read_text() == before
    kept.chmod(0o750)
    with pytest.raises(ConfigError, match="mode 0750 lets others in"):
        Credentials("secure", 2, secrets_dir=kept)


def test_tls_certs_are_made_or_taken_from_a_complete_folder(tmp_path: Path) -> None:
    made = Credentials("tls", 2, secrets_dir=tmp_path / "made")
    made.create()
    assert missing_certs(tmp_path / "made", 2) == [] and made.certs == tmp_path / "made"
    assert stat.S_IMODE((tmp_path / "made" / "robot-1.key").stat().st_mode) == 0o600
    given = Credentials("tls", 2, certs_dir=tmp_path / "made")
    given.create()  # writes nothing
    assert given.folder is None
    args = given.client_args("robot-1")  # robot 1's own folder, not the whole --certs DIR
    assert args[:3] == ["--profile", "tls", "--certs"] and args[4:] == ["--user", "robot-1"]
    own = Path(args[3])
    assert own != tmp_path / "made" and sorted(os.listdir(own)) == ["ca.pem", "robot-1.key",
                                                                    "robot-1.pem"]
    assert (own / "robot-1.key").read_bytes() == (tmp_path / "made" / "robot-1.key").read_bytes()
    given.remove()
    assert not own.exists() and (tmp_path / "made" / "robot-1.key").is_file()
    with pytest.raises(ConfigError, match=r"missing robot-2\.pem, robot-2\.key"):
        Credentials("tls", 3, certs_dir=tmp_path / "made")
    (tmp_path / "made" / "world.key").unlink()
    with pytest.raises(ConfigError, match=r"missing world\.key"):
        Credentials("tls", 2, certs_dir=tmp_path / "made")


def test_tls_certs_for_another_host_are_refused(tmp_path: Path) -> None:
    assert main(["certs", "--out", str(tmp_path), "--robots", "1", "--host", "router.lab"]) == 0
    with pytest.raises(ConfigError, match="not valid for host localhost"):
        Credentials("tls", 1, certs_dir=tmp_path)


@pytest.mark.parametrize(("argv", "message"), [
    (["--profile", "bogus"], "--profile 'bogus' is unknown; known: local, secure, tls"),
    (["--profile", "secure", "--certs", "c"], "--certs is for --profile tls"),
    (["--certs", "c"], "--certs is for --profile tls, not --profile local"),
    (["--secrets", "s"], "--secrets is for --profile secure or tls"),
    (["--profile", "tls", "--certs", "c", "--secrets", "s"], "not both"),
    (["--profile", "tls", "--certs", "nowhere"], "--certs nowhere: no such folder"),
])
def test_spawn_profile_errors_are_one_line(argv: list[str], message: str,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    port = free_port()
    assert main(["spawn", "fig5", "--n", "2", "--port", str(port), *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err, err
    assert leftovers(f":{port}") == []  # nothing was started


def _intruders_are_refused(profile: str, ep: str, folder: Path) -> None:
    """Sessions without credentials / certificate cannot open; the recorder's identity can."""
    if profile == "secure":
        with pytest.raises(zenoh.ZError):
            zenoh.open(session_config("client", connect=[ep]))  # no credentials at all
        with pytest.raises(zenoh.ZError):
            zenoh.open(session_config("client", connect=[ep], profile="secure",
                                      user="recorder", password="guess"))
        good = session_config("client", connect=[ep], profile="secure", user="recorder",
                              password=read_password(folder / "recorder.pw"))
    else:
        with pytest.raises(zenoh.ZError):
            zenoh.open(session_config("client", connect=[ep]))  # no TLS settings at all
        plain = session_config("client", connect=[ep])  # trusts the CA, shows no certificate
        plain.insert_json5("transport/link/tls/root_ca_certificate",
                           f'"{folder / "ca.pem"}"')
        with pytest.raises(zenoh.ZError):
            zenoh.open(plain)
        good = session_config("client", connect=[ep], profile="tls", user="recorder",
                              certs=folder)
    heard: list[WorldState] = []
    cond = threading.Condition()

    def on_state(sample: zenoh.Sample) -> None:
        with cond:
            heard.append(WorldState.decode(sample.payload.to_bytes()))
            cond.notify_all()

    with zenoh.open(good) as session:
        sub = session.declare_subscriber(Keys().state, on_state)
        with cond:
            assert cond.wait_for(lambda: heard, 15), "the recorder's identity heard no state"
        sub.undeclare()


def _handed_files(marker: str, launcher_folder: Path) -> dict[str, tuple[Path, set[str]]]:
    """Identity -> (its folder, the credential files in it) of each running child of the swarm,
    read from its command line (``--certs DIR``, ``--password-file F``, ``--users F``).

    Every such folder must be the child's own (mode 0700, files 0600), and no child may be told
    of the launcher's folder, in its command line or its environment.
    """
    found: dict[str, tuple[Path, set[str]]] = {}
    for line in leftovers(marker):
        pid = int(line.split(":", 1)[0])
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().decode().split("\0")
        environ = Path(f"/proc/{pid}/environ").read_bytes().decode(errors="replace")
        assert str(launcher_folder) not in " ".join(argv) + environ, argv
        who = (argv[argv.index("--user") + 1] if "--user" in argv else
               "router" if "router" in argv else "?")
        paths = [Path(argv[argv.index(flag) + 1]) for flag in ("--certs", "--password-file",
                                                                "--users") if flag in argv]
        assert len(paths) == 1, argv
        own = paths[0] if paths[0].is_dir() else paths[0].parent
        assert stat.S_IMODE(own.stat().st_mode) == 0o700 and own != launcher_folder
        files = {p.name for p in own.iterdir()}
        assert all(stat.S_IMODE((own / f).stat().st_mode) == 0o600 for f in files)
        found[who] = (own, files)
    return found


@pytest.mark.integration
@pytest.mark.parametrize("profile", ["secure", "tls"])
def test_spawn_with_profile_runs_a_protected_swarm(profile: str, tmp_path: Path) -> None:
    port = free_port()
    args = [str(port) if a == "7447" else a for a in readme_spawn_lines()[profile]]
    ep = f"tcp/127.0.0.1:{port}" if profile == "secure" else f"tls/localhost:{port}"
    with Proc(args, cwd=tmp_path) as spawn:
        folder = Path(spawn.wait_for(r"^spawn: credentials in (\S+) \(removed", 60).group(1))
        spawn.wait_for(r"^READY spawn n=3", 60)
        spawn.wait_for(r"alive=3/3", 30)
        assert len(leftovers(ep)) == 6  # router, world, recorder, 3 agents
        handed = _handed_files(ep, folder)
        own = ({"ca.pem", "{}.pem", "{}.key"} if profile == "tls" else {"{}.pw"})
        for who in ["world", "recorder", "robot-0", "robot-1", "robot-2"]:
            assert handed[who][1] == {name.format(who) for name in own}, handed
        assert handed["router"][1] == ({"ca.pem", "router.pem", "router.key"}
                                       if profile == "tls" else {USERS_FILE})
        assert (folder / "ca.key").is_file() == (profile == "tls")  # it stays with the launcher
        _intruders_are_refused(profile, ep, folder)
        assert spawn.wait(60) == 0, spawn.output
    assert "stopped 6 processes; all exited with code 0" in spawn.output, spawn.output
    assert f"router on {ep}" in spawn.output
    assert leftovers(ep) == []
    assert not folder.exists()  # the temporary credentials are gone after a clean stop
    assert not [own for own, _ in handed.values() if own.exists()]  # and the copies handed out
    out = tmp_path / args[args.index("--record") + 1]
    states = [WorldState.decode(m.data) for m in iter_messages(out, ["world_state"])]
    assert any(len(s.ids) == 3 and s.alive.all() for s in states), len(states)
    commanders = {Command.decode(m.data).id for m in iter_messages(out, ["command"])}
    assert commanders == {0, 1, 2}
    # The world tracks recorders with one wildcard publisher (world/served/*) through the ACL.
    sensed = {SenseExchange.decode(m.data).request.id
              for m in iter_messages(out, ["sense_exchange"])}
    assert sensed == {0, 1, 2}


@pytest.mark.integration
def test_a_failed_secure_launch_stops_everything_and_keeps_no_credentials(
        tmp_path: Path) -> None:
    port = free_port()
    launcher = Launcher(SwarmSpec(scenario="fig5", n=2, port=port, profile="secure",
                                  startup_timeout=60, log_dir=tmp_path,
                                  agent_args=("--scenario", str(tmp_path / "missing.toml"))))
    with pytest.raises(LaunchError) as err, launcher:
        pytest.fail("the launch should have failed")
    assert "agent" in str(err.value) and "exited with code 2" in str(err.value)
    assert [p.name for p in launcher.parts[:2]] == ["router", "world"]
    assert all(p.popen.poll() is not None for p in launcher.parts)
    assert launcher.exit_codes["router"] == 0 and launcher.exit_codes["world"] == 0
    assert launcher.creds.folder is not None and not launcher.creds.folder.exists()
    assert leftovers(f"127.0.0.1:{port}") == []
