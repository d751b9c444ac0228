"""
The experiment tooling around the algorithms: benchmarks (specs, the runner, records, summaries,
statistics, plots), their runs on a Ray cluster and Optuna tuning on one, speed measurements
(:mod:`sb3_pg.experiments.speed`) and peers from other libraries (:mod:`sb3_pg.experiments.peers`).
:mod:`sb3_pg.zoo` (the rl-zoo glue) never imports this package; the ``sb3-pg`` command
(:mod:`sb3_pg.cli`) reaches both.
"""
