"""``python -m deploy.child COMMAND ...``: a ``tfa`` command that dies with its launcher.

Rules:
1. The launcher (``deploy.launch.launcher``) starts every part of a swarm through this module with
   ``TFA_PARENT_PID`` set to the pid of the part's parent: its own, or for an agent, forked by
   ``deploy.launch.forked`` and run here as ``__main__``, the forkserver's. Before anything
   else, the child asks Linux to send it SIGTERM when that parent dies
   (``prctl(PR_SET_PDEATHSIG)``), then checks the parent is still the one named (it may have
   died before the request), so a launcher killed with SIGKILL leaves no orphans: each part
   stops as on SIGTERM (cleanly, exit 0). A forked agent also watches the launcher itself
   (``deploy.launch.forked``, rule 3).
2. Then it is exactly ``deploy.cli.main``. Without ``TFA_PARENT_PID`` (or off Linux) it is only
   ``deploy.cli.main``.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys

from deploy.launch import PARENT_ENV

PR_SET_PDEATHSIG = 1


def die_with_parent() -> None:
    """Requests SIGTERM on the death of the parent named by ``TFA_PARENT_PID``; exits if it is
    already gone."""
    expected = os.environ.get(PARENT_ENV)
    if not expected or not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    except (OSError, AttributeError):
        return
    if str(os.getppid()) != expected:
        sys.exit(0)


if __name__ == "__main__":
    die_with_parent()
    from deploy.cli import main

    sys.exit(main())
