"""Importing this module loads the agent's compiled reply reader (``agents.kernel.reply.load``):
for a process that forks agents (the launcher's forkserver lists it among its preloads), so
that every child starts with the compiled code in memory instead of loading it again.

Rules:
1. Its import compiles the kernel, or loads it from numba's cache: seconds on a machine's
   first run, well under one second later. Nothing else imports it.
"""

from agents.kernel.reply import load

load()
