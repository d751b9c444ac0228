"""
sb3-pg inside rl-baselines3-zoo: :func:`register` adds our algorithms and their Optuna samplers
to rl_zoo3's tables, so rl_zoo3's own ``train``, ``enjoy``, plotting and tuning run them.

Our names carry the package's prefix (``sb3pg_vpg``, ``sb3pg_npg``, ``sb3pg_trpo``, ``sb3pg_acktr``,
the maskable ``sb3pg_vpg_mask``, ``sb3pg_npg_mask``, ``sb3pg_trpo_mask``, ``sb3pg_acktr_mask`` and the recurrent
``sb3pg_vpg_lstm``, ``sb3pg_npg_lstm``, ``sb3pg_trpo_lstm``), so that ``sb3pg_trpo``
(ours) and ``trpo`` (sb3-contrib's) can run side by side in one command. rl_zoo3 has no name for
sb3-contrib's ``MaskablePPO``: it is registered as ``ppo_mask``, the peer of the maskable ones.
"""

from sb3_contrib import MaskablePPO
from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_pg import (
    ACKTR,
    NPG,
    TRPO,
    MaskableACKTR,
    MaskableNPG,
    MaskableTRPO,
    MaskableVanillaPG,
    RecurrentNPG,
    RecurrentTRPO,
    RecurrentVanillaPG,
    VanillaPG,
)

ZOO_ALGOS: dict[str, type[BaseAlgorithm]] = {
    "sb3pg_vpg": VanillaPG, "sb3pg_npg": NPG, "sb3pg_trpo": TRPO, "sb3pg_acktr": ACKTR,
    "sb3pg_vpg_mask": MaskableVanillaPG, "sb3pg_npg_mask": MaskableNPG, "sb3pg_trpo_mask": MaskableTRPO,
    "sb3pg_acktr_mask": MaskableACKTR,
    "sb3pg_vpg_lstm": RecurrentVanillaPG, "sb3pg_npg_lstm": RecurrentNPG, "sb3pg_trpo_lstm": RecurrentTRPO,
}
#: sb3-contrib's algorithms rl_zoo3 has no name for, registered by us
CONTRIB_ALGOS: dict[str, type[BaseAlgorithm]] = {"ppo_mask": MaskablePPO}
#: The rl-zoo names whose training, evaluation and ``enjoy`` read the env's action masks
MASKABLE_ALGOS = ("sb3pg_vpg_mask", "sb3pg_npg_mask", "sb3pg_trpo_mask", "sb3pg_acktr_mask", "ppo_mask")


def register() -> None:
    """
    Add our algorithms (and ``ppo_mask``) to rl_zoo3's ``ALGOS``, ``HYPERPARAMS_SAMPLER`` and
    ``HYPERPARAMS_CONVERTER``, and to gymnasium's registry the masking benchmark's envs and
    rl-zoo's own (``CartPoleNoVel-v1`` ...: rl_zoo3 registers them only when its ``import_envs`` is imported).
    """
    import rl_zoo3.import_envs  # noqa: F401
    from rl_zoo3 import hyperparams_opt, utils

    from sb3_pg.envs.masked import register_masked_envs
    from sb3_pg.zoo import samplers

    utils.ALGOS.update(ZOO_ALGOS)
    utils.ALGOS.update(CONTRIB_ALGOS)
    # A maskable or recurrent algorithm takes its feed-forward parent's hyperparameters, and so its sampler
    sampler = hyperparams_opt.HYPERPARAMS_SAMPLER
    sampler.update(sb3pg_vpg=samplers.sample_vpg_params, sb3pg_npg=samplers.sample_npg_params,
                   sb3pg_trpo=samplers.sample_trpo_params, sb3pg_acktr=samplers.sample_acktr_params)
    sampler.update(sb3pg_vpg_mask=sampler["sb3pg_vpg"], sb3pg_npg_mask=sampler["sb3pg_npg"],
                   sb3pg_trpo_mask=sampler["sb3pg_trpo"], sb3pg_acktr_mask=sampler["sb3pg_acktr"], ppo_mask=sampler["ppo"])
    sampler.update(sb3pg_vpg_lstm=sampler["sb3pg_vpg"], sb3pg_npg_lstm=sampler["sb3pg_npg"],
                   sb3pg_trpo_lstm=sampler["sb3pg_trpo"])
    converter = hyperparams_opt.HYPERPARAMS_CONVERTER
    converter.update({name: samplers.convert_params for name in ZOO_ALGOS})
    converter["ppo_mask"] = converter["ppo"]
    register_masked_envs()
