"""Analysis of runs: the metrics of a recording (``report``), the paper's experiments and their
checks (``reproduction``), the checks and the off/on comparison of robots with bodies
(``safe_variants``), the audit that recomputes every recorded command with its law
(``audit``) and the laws side by side on the same seeds (``compare``).

Rules:
1. Owns judgements on a run: what is measured, checked and flagged; the numbers come from
   ``world.metrics``, ``world.swarm_metrics`` and ``world.lattice``, and the laws from
   ``agents`` (``agents.laws``).
2. May import ``protocol``, ``agents``, ``world``, ``deploy.recording`` and ``deploy.view``;
   never the command line (``deploy.cli``, ``deploy.commands``). It prints nothing: the
   commands show its results.
"""
