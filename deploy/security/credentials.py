"""The private credentials of a ``tfa spawn`` under the ``secure`` or ``tls`` profile.

Rules:
1. ``Credentials(profile, n, secrets, certs)`` only checks (no file is written): the profile is
   known, ``--certs`` goes with ``tls`` only, ``--secrets`` with ``secure``/``tls`` only and not
   with ``--certs``, a given ``--certs DIR`` is complete, a given ``--secrets DIR`` is private.
2. ``create()`` makes the private folder (mode 0700): a temporary one, deleted by
   ``remove()``, or ``--secrets DIR``, which is kept. ``secure``: a router dictionary
   ``users.txt`` of fresh random passwords (``secrets.token_urlsafe``) for the identities of
   ``deploy.security.acl.Users`` (world, recorder, robot-0..n-1) and one ``<user>.pw`` each,
   every file mode 0600, written once (never overwritten). ``tls``: the certificates of ``tfa
   certs`` (the same function, ``deploy.security.certs.write_certs``) for n robots and host
   ``localhost``; none with ``--certs DIR``.
3. It hands out the zenoh flags of each identity, never a password (processes read their own
   password file), and the zenoh config of the launcher's own session. It starts no process.
4. Each process is handed only its own credentials: a private folder of its own (``tfa-<user>-*``,
   mode 0700, outside the launcher's folder) with copies of what it needs and nothing else:
   ``tls``: ``ca.pem`` and its own ``.pem`` and ``.key``; ``secure``: its own ``.pw`` (the
   router: ``users.txt``). ``ca.key`` and the other identities never leave the launcher's
   folder. ``remove_handed()`` deletes these copies (the launcher's own folder has the originals).
"""

from __future__ import annotations

import os
import secrets
import shutil
import stat
import tempfile
from pathlib import Path

import zenoh

from deploy.security.acl import Users, dictionary_text
from deploy.zenoh.config import profiles, read_password, session_config
from protocol.errors import ConfigError

#: The host of the tls router's endpoint and of its certificate's SAN.
TLS_HOST = "localhost"
USERS_FILE = "users.txt"
#: The name of the router's identity (its certificate ``router.pem``, under tls).
ROUTER = "router"


def endpoint(profile: str, port: int) -> str:
    """The router's endpoint of a spawned swarm: tls on ``localhost``, tcp on 127.0.0.1."""
    return f"tls/{TLS_HOST}:{port}" if profile == "tls" else f"tcp/127.0.0.1:{port}"


def identities(n: int, users: Users | None = None) -> list[str]:
    """The users of a swarm of n robots: world, recorder, robot-0 ... robot-<n-1>."""
    users = users or Users()
    return [users.world, users.recorder, *(users.robot(i) for i in range(n))]


def missing_certs(folder: Path, n: int) -> list[str]:
    """The files a tls swarm of n robots needs in ``folder`` that are not there."""
    names = ["ca.pem"] + [f"{who}.{ext}" for who in ["router", *identities(n)]
                          for ext in ("pem", "key")]
    return [name for name in names if not (folder / name).is_file()]


class Credentials:
    """The identities of one spawned swarm (see the module rules).

    Args:
        profile: ``local``, ``secure`` or ``tls``.
        n: The number of robots.
        secrets_dir: ``--secrets DIR`` (kept), or None for a temporary folder.
        certs_dir: ``--certs DIR`` (tls only), or None to generate the certificates.

    Raises:
        ConfigError: for any of the checks of rule 1, naming the flag and the file.
    """

    def __init__(self, profile: str, n: int, secrets_dir: Path | None = None,
                 certs_dir: Path | None = None) -> None:
        if profile not in profiles():
            raise ConfigError(f"--profile {profile!r} is unknown; known: "
                              f"{', '.join(profiles())}")
        if certs_dir is not None and profile != "tls":
            raise ConfigError(f"--certs is for --profile tls, not --profile {profile}")
        if secrets_dir is not None and profile == "local":
            raise ConfigError("--secrets is for --profile secure or tls; local has none")
        if secrets_dir is not None and certs_dir is not None:
            raise ConfigError("give --certs DIR (existing certificates) or --secrets DIR "
                              "(where new ones go), not both")
        self.profile = profile
        self.n = n
        self.users = Users()
        self.certs = Path(certs_dir) if certs_dir is not None else None
        if self.certs is not None:
            if not self.certs.is_dir():
                raise ConfigError(f"--certs {self.certs}: no such folder (make it with "
                                  f"'tfa certs --out {self.certs} --robots {n} --host "
                                  f"{TLS_HOST}')")
            missing = missing_certs(self.certs, n)
            if missing:
                raise ConfigError(f"--certs {self.certs}: missing {', '.join(missing[:4])}"
                                  + (f" and {len(missing) - 4} more" if len(missing) > 4
                                     else "")
                                  + f" (a swarm of {n} robots needs ca.pem and a .pem and "
                                    f".key for router, world, recorder and robot-0 ... "
                                    f"robot-{n - 1})")
            _check_router_host(self.certs / "router.pem")
        self._given = Path(secrets_dir) if secrets_dir is not None else None
        if self._given is not None:
            _check_private(self._given)
        self.folder: Path | None = None
        self._handed: dict[str, Path] = {}   # user -> that process's own folder (rule 4)

    @property
    def needed(self) -> bool:
        """True if the profile authenticates (a router and per-identity flags are needed)."""
        return self.profile != "local"

    @property
    def temporary(self) -> bool:
        """True if the private folder is a temporary one (``remove()`` deletes it)."""
        return self.folder is not None and self._given is None

    def create(self) -> None:
        """Makes the private folder and its files (rule 2); nothing for ``local``."""
        if not self.needed or (self.profile == "tls" and self.certs is not None):
            return
        if self._given is None:
            self.folder = Path(tempfile.mkdtemp(prefix="tfa-secrets-"))  # mode 0700
        else:
            self._given.mkdir(mode=0o700, parents=True, exist_ok=True)
            self._given.chmod(0o700)
            self.folder = self._given
        if self.profile == "secure":
            names = [USERS_FILE, *(f"{user}.pw" for user in identities(self.n))]
            clash = [name for name in names if (self.folder / name).exists()]
            if clash:
                raise ConfigError(f"--secrets {self.folder}: would overwrite "
                                  f"{', '.join(clash[:3])}; name a new or empty folder")
            passwords = {user: secrets.token_urlsafe(24) for user in identities(self.n)}
            _write_private(self.folder / USERS_FILE, dictionary_text(passwords))
            for user, password in passwords.items():
                _write_private(self.folder / f"{user}.pw", password + "\n")
        else:
            _make_certs(self.folder, self.n)
            self.certs = self.folder

    def remove(self) -> None:
        """Deletes a temporary private folder (a ``--secrets DIR`` is kept) and the copies."""
        self.remove_handed()
        if self.temporary and self.folder is not None:
            shutil.rmtree(self.folder, ignore_errors=True)

    def remove_handed(self) -> None:
        """Deletes every process's own folder of copies (rule 4)."""
        for folder in self._handed.values():
            shutil.rmtree(folder, ignore_errors=True)
        self._handed.clear()

    def handed(self, user: str) -> Path:
        """The private folder of the process acting as ``user``: copies of its own credentials
        only (rule 4), made on first use."""
        if user in self._handed:
            return self._handed[user]
        if self.profile == "tls":
            assert self.certs is not None, "create() first"
            sources = [self.certs / "ca.pem", self.certs / f"{user}.pem",
                       self.certs / f"{user}.key"]
        else:
            sources = [self._file(USERS_FILE if user == ROUTER else f"{user}.pw")]
        folder = Path(tempfile.mkdtemp(prefix=f"tfa-{user}-"))  # mode 0700
        self._handed[user] = folder
        for source in sources:
            _write_private(folder / source.name, source.read_text(encoding="utf-8"))
        return folder

    def router_args(self) -> list[str]:
        """The credential flags of ``tfa router`` (its own identity and the dictionary; none
        under ``local``)."""
        if self.profile == "local":
            return []
        if self.profile == "secure":
            return ["--profile", "secure", "--users", str(self.handed(ROUTER) / USERS_FILE)]
        return ["--profile", "tls", "--certs", str(self.handed(ROUTER))]

    def client_args(self, user: str) -> list[str]:
        """The credential flags of a client process acting as ``user``."""
        if self.profile == "secure":
            return ["--profile", "secure", "--user", user,
                    "--password-file", str(self.handed(user) / f"{user}.pw")]
        if self.profile == "tls":
            return ["--profile", "tls", "--certs", str(self.handed(user)), "--user", user]
        return []

    def session_config(self, user: str, connect: str) -> zenoh.Config:
        """The zenoh config of a client session acting as ``user``, connected to ``connect``."""
        if self.profile == "secure":
            return session_config("client", connect=[connect], profile="secure", user=user,
                                  password=read_password(self._file(f"{user}.pw")))
        if self.profile == "tls":
            return session_config("client", connect=[connect], profile="tls", user=user,
                                  certs=self.certs)
        return session_config("client", connect=[connect])

    def _file(self, name: str) -> Path:
        assert self.folder is not None, "create() first"
        return self.folder / name


def _check_private(folder: Path) -> None:
    """A ``--secrets DIR`` must be a folder only its owner can enter, or not exist yet."""
    if not folder.exists():
        return
    if not folder.is_dir():
        raise ConfigError(f"--secrets {folder}: not a folder")
    mode = stat.S_IMODE(folder.stat().st_mode)
    if mode & 0o077:
        raise ConfigError(f"--secrets {folder}: mode {mode:04o} lets others in; "
                          f"'chmod 700 {folder}' or name a new folder")


def _check_router_host(pem: Path) -> None:
    """The router's certificate must name ``TLS_HOST`` in its SAN (clients check it)."""
    from cryptography import x509

    try:
        cert = x509.load_pem_x509_certificate(pem.read_bytes())
        names = cert.extensions.get_extension_for_class(
            x509.SubjectAlternativeName).value.get_values_for_type(x509.DNSName)
    except (ValueError, x509.ExtensionNotFound):
        names = []
    if TLS_HOST not in names:
        raise ConfigError(f"--certs: {pem} is not valid for host {TLS_HOST} (its names: "
                          f"{', '.join(names) or 'none'}); make it with 'tfa certs --host "
                          f"{TLS_HOST}'")


def _write_private(path: Path, text: str) -> None:
    """Writes a new file of mode 0600 (``create`` checked that none exists)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as out:
        out.write(text)


def _make_certs(folder: Path, n: int) -> None:
    """What ``tfa certs --out FOLDER --robots N --host localhost`` writes."""
    from deploy.security.certs import write_certs

    write_certs(folder, n, (TLS_HOST,))
