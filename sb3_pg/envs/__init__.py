"""Toy tasks of the benchmarks (:mod:`sb3_pg.envs.masked`) and the invalid-action count their wrappers set."""
