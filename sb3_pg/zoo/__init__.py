"""
sb3-pg inside rl-baselines3-zoo: :func:`register` adds our algorithms and their Optuna samplers
to rl_zoo3's tables, so rl_zoo3's own ``train``, ``enjoy``, plotting and tuning run them.

Our names carry the package's prefix (``sb3pg_vpg``, ``sb3pg_npg``, ``sb3pg_trpo``), so that
``sb3pg_trpo`` (ours) and ``trpo`` (sb3-contrib's) can run side by side in one command.
"""

from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_pg import NPG, TRPO, VanillaPG

ZOO_ALGOS: dict[str, type[BaseAlgorithm]] = {"sb3pg_vpg": VanillaPG, "sb3pg_npg": NPG, "sb3pg_trpo": TRPO}


def register() -> None:
    """Add our algorithms to rl_zoo3's ``ALGOS``, ``HYPERPARAMS_SAMPLER`` and ``HYPERPARAMS_CONVERTER``."""
    from rl_zoo3 import hyperparams_opt, utils

    from sb3_pg.zoo import samplers

    utils.ALGOS.update(ZOO_ALGOS)
    hyperparams_opt.HYPERPARAMS_SAMPLER.update(
        sb3pg_vpg=samplers.sample_vpg_params, sb3pg_npg=samplers.sample_npg_params, sb3pg_trpo=samplers.sample_trpo_params
    )
    hyperparams_opt.HYPERPARAMS_CONVERTER.update({name: samplers.convert_params for name in ZOO_ALGOS})
