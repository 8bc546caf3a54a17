"""Launching a swarm of processes: the all-or-nothing launcher (``launcher``), one launched
process and its checks (``part``), agents forked from one preloaded interpreter (``forked``),
what to launch (``spec``), what a part's exit during the run means (``supervise``) and the
status shown while it runs (``spawn_status``).

Rules:
1. Owns processes: their start, readiness, stop and exit codes. Every part runs as
   ``python -m deploy.child COMMAND ...`` (an agent: forked, then that module run as
   ``__main__``): a command line, named here as a string, never imported.
2. May import ``protocol``, ``world``, ``deploy.security`` and ``deploy.zenoh``; never the
   command line (``deploy.cli``, ``deploy.commands``, ``deploy.child``).
"""

#: The environment variable that names the launcher's pid to each part (``deploy.child``
#: reads it); kept here so a child imports nothing more to find it.
PARENT_ENV = "TFA_PARENT_PID"
