"""Parameter sweeps of the batch simulator: a grid of scenario values times seeds, run in
parallel on the local cores or a Dask distributed cluster, one row per run.

Rules:
1. ``plan`` turns the command line's grid into validated runs before any run starts (an
   unknown key, an empty grid or a bad value is a ``ConfigError``); ``work`` is the one
   function a worker runs (pure: scenario text and seeds in, rows out); ``execute`` schedules
   the work and writes each finished run atomically, so a killed sweep resumes without redoing
   or losing a run; ``tables`` writes the runs table, the summary with confidence intervals and
   the plots.
2. May import ``protocol``, ``agents``, ``world`` and ``deploy.analysis`` (the metrics of
   ``tfa report``); never the command line (``deploy.cli``, ``deploy.commands``).
"""
