"""Benchmarks that print figures: the batch simulator against a literal per-robot baseline
(``sim``) and a swarm of processes (``spawn``). Never timed unit tests.

Rules:
1. Each module has ``HELP``, ``add_arguments(parser)`` and ``run(args) -> int``, called by
   ``tfa bench`` (``deploy.commands.bench``).
2. May import ``protocol``, ``agents``, ``world`` and ``deploy.launch``; never the command line
   (``deploy.cli``, ``deploy.commands``).
"""
