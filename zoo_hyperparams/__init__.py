"""rl-zoo hyperparameter YAMLs of sb3-pg, shipped as package data (``sb3_pg.zoo_hyperparams``)."""
