"""Analysis of runs: the metrics of a recording (``report``), the paper's experiments and their
checks (``reproduction``), the checks and the off/on comparison of robots with bodies
(``safe_variants``) and the audit that recomputes every recorded command with the law
(``audit``).

Rules:
1. Owns judgements on a run: what is measured, checked and flagged; the numbers come from
   ``world.metrics`` and ``world.swarm_metrics``, and the law from ``agents``.
2. May import ``protocol``, ``agents``, ``world``, ``deploy.recording`` and ``deploy.view``;
   never the command line (``deploy.cli``, ``deploy.commands``). It prints nothing: the
   commands show its results.
"""
