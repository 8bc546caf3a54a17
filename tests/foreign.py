"""Tools nobody here wrote, as a new user would run them on our files and servers.

Rules:
1. ``doctor(path)`` runs ``pymcap-cli doctor`` (an MCAP validator, in the test extra) and fails
   on any error or warning it reports; info findings are allowed (``ALLOWED_INFO`` says why).
2. ``node_modules()`` installs the npm packages ``NODE_PACKAGES`` once into a cache folder
   (``$TFA_TEST_CACHE`` or ``~/.cache/tfa-swarm-tests``), keyed by the package list; it skips
   the test, saying why, when node or npm is missing or the install fails (no registry).
3. ``ts_read(path)`` reads a file with ``@mcap/core``, the official TypeScript reader
   (``tests/node/read_mcap.js``), and returns what it found.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import pytest

HERE = Path(__file__).resolve().parent
#: npm packages the foreign-client tests use, pinned to the majors they were written against.
NODE_PACKAGES = ("@mcap/core@2", "fzstd@0.1", "@foxglove/ws-protocol@0.8", "ws@8")
#: Doctor findings of severity info that our files have by design.
ALLOWED_INFO = {
    "MISSING_SUMMARY_OFFSETS",  # optional; mcap's writer would point them at empty groups
    "NO_ATTACHMENTS", "SMALL_CHUNKS",  # small chunks bound what a crash loses
    "NO_METADATA", "NO_SCHEMAS", "EMPTY_CHANNEL_MESSAGE_COUNTS",
    "NON_MONOTONIC_LOG_TIME",  # live traffic: log time is each message's arrival
}


def doctor(path: Path) -> dict[str, Any]:
    """Runs ``pymcap-cli doctor`` on ``path``; asserts exit 0 and no error or warning.

    Returns:
        The doctor's summary line (records, messages, chunks, counts by severity).
    """
    exe = Path(sys.executable).with_name("pymcap-cli")
    proc = subprocess.run([str(exe), "doctor", "--format", "jsonl", str(path)],
                          capture_output=True, text=True, timeout=300, check=False)
    lines = [json.loads(line) for line in proc.stdout.splitlines() if line.startswith("{")]
    findings = [x for x in lines if x.get("type") == "finding"]
    bad = [x for x in findings if x["severity"] != "info" or x["code"] not in ALLOWED_INFO]
    assert proc.returncode == 0 and not bad, f"doctor on {path}: {bad or proc.stderr}"
    summary = next(x for x in lines if x.get("type") == "summary")
    assert summary["errors"] == 0 and summary["warnings"] == 0 and summary["complete"], summary
    return summary


def node_modules() -> Path:
    """The cached ``node_modules`` folder holding ``NODE_PACKAGES`` (rule 2)."""
    node, npm = shutil.which("node"), shutil.which("npm")
    if node is None or npm is None:
        pytest.skip("node and npm are needed to run @mcap/core and @foxglove/ws-protocol "
                    "(not found on PATH)")
    root = Path(os.environ.get("TFA_TEST_CACHE", Path.home() / ".cache" / "tfa-swarm-tests"))
    key = hashlib.sha256(" ".join(NODE_PACKAGES).encode()).hexdigest()[:12]
    folder = root / f"node-{key}"
    if (folder / "node_modules" / ".complete").exists():
        return folder / "node_modules"
    root.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(dir=root, prefix="install-"))
    proc = subprocess.run([npm, "install", "--no-audit", "--no-fund", "--silent",
                           "--prefix", str(work), *NODE_PACKAGES],
                          capture_output=True, text=True, timeout=600, check=False)
    if proc.returncode != 0:
        shutil.rmtree(work, ignore_errors=True)
        pytest.skip(f"npm install {' '.join(NODE_PACKAGES)} failed (no registry?): "
                    f"{proc.stderr.strip()[-300:]}")
    (work / "node_modules" / ".complete").touch()
    try:
        work.rename(folder)
    except OSError:  # another run installed it meanwhile
        shutil.rmtree(work, ignore_errors=True)
    return folder / "node_modules"


def run_node(script: Path, *args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    """Runs a node script of ``tests/node`` with the cached packages on its module path."""
    modules = node_modules()
    return subprocess.run(["node", str(script), *args], capture_output=True, text=True,
                          timeout=timeout, check=False,
                          env={**os.environ, "NODE_PATH": str(modules)})


def ts_read(path: Path) -> dict[str, Any]:
    """Reads ``path`` with ``@mcap/core`` (rule 3); asserts the reader raised nothing."""
    proc = run_node(HERE / "node" / "read_mcap.js", str(path))
    assert proc.returncode == 0, f"@mcap/core on {path}: {proc.stderr}"
    result: dict[str, Any] = json.loads(proc.stdout.strip().splitlines()[-1])
    return result
