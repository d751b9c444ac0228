"""
The critic fitted by K-FAC (``value_fitter="kfac"``; ACKTR's critic, Wu et al. 2017 sec. 3.2).

The value ``v(s)`` is read as the mean of a Gaussian of unit variance, so the Fisher of the critic
is its Gauss-Newton matrix ``F = E_s[J^T J]``, ``J = dv(s)/dphi``: the Hessian of the loss
``0.5 E[(v - target)^2]`` without its second-derivative term, and exact for a linear critic.
:class:`KroneckerFactoredGaussNewton` factors it layer by layer as K-FAC does the actor's Fisher
(:mod:`sb3_pg.common.kfac`): ``A`` of each layer's inputs, ``G`` of the gradients of ``v`` itself
(no sampling: the output's Fisher is 1). Each of the fit's steps moves the critic along
``d = F^-1 grad`` by ``eta = min(eta_max, sqrt(2 delta_v / d^T F d))``: its own trust region, the
KL between the unit-variance Gaussians before and after the step, ``0.5 E[(v' - v)^2]``, kept
to ``delta_v`` under K-FAC's quadratic model.
"""

import math
from collections.abc import Sequence
from typing import Any

import torch as th
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.type_aliases import PyTorchObs
from torch import nn

from sb3_pg.common.flat import assign_flat_parameters, flat_grad, flat_parameters
from sb3_pg.common.kfac import KroneckerFactoredFisher
from sb3_pg.common.policy_parts import predict_values_for_fit


class KroneckerFactoredGaussNewton(KroneckerFactoredFisher):
    """
    K-FAC of the critic's Gauss-Newton matrix, kept up to date batch by batch; ``update(obs,
    time_feature)`` folds in a batch (``time_feature``: ``t / T`` of each observation, for a critic
    that reads it).

    :param policy: The actor-critic policy
    :param params: The critic's parameters (:func:`~sb3_pg.common.policy_parts.critic_parameters`)
    :param stat_decay: Decay of the factors' running averages
    :param damping: Tikhonov damping ``lambda``, factored over each layer's two factors
    :param inverse_update_freq: Invert the damped factors every this many updates
    :raises ValueError: for a critic with a parameter outside an ``nn.Linear`` or ``nn.Conv2d``
    """

    def __init__(self, policy: ActorCriticPolicy, params: Sequence[nn.Parameter], stat_decay: float = 0.95,
                 damping: float = 1e-2, inverse_update_freq: int = 1):
        super().__init__(policy, params, stat_decay, damping, inverse_update_freq, estimate="sampled")
        if self.exact_params:
            shapes = [tuple(p.shape) for p in self.exact_params]
            raise ValueError(f"value_fitter='kfac' factors a critic of nn.Linear and nn.Conv2d layers; this one also has "
                             f"parameters of shapes {shapes} outside them: use value_fitter='lbfgs' or 'adam'")

    def _modules(self) -> Any:
        return self.policy.modules()

    def _forward(self, obs: PyTorchObs, time_feature: Any) -> th.Tensor:
        return predict_values_for_fit(self.policy, obs, time_feature)

    def _output_gradient_columns(self, values: th.Tensor, layer_outputs: list[th.Tensor],
                                 time_feature: Any) -> tuple[list[tuple[th.Tensor, ...]], int]:
        # The output's Fisher is 1: G from the gradients of v itself, exactly (each state's v reads its own rows)
        return [th.autograd.grad(values.sum(), layer_outputs)], values.shape[0]

    def exact_batch_block(self, obs: PyTorchObs) -> th.Tensor | None:
        return None  # no parameter outside the factored layers (checked at construction)


def fit_full_batch_kfac(policy: ActorCriticPolicy, curvature: KroneckerFactoredGaussNewton, obs: PyTorchObs,
                        targets: th.Tensor, n_steps: int, max_step_size: float, max_kl: float,
                        time_feature: th.Tensor | None = None) -> dict[str, float]:
    """
    Fold the batch into the critic's K-FAC factors, then ``n_steps`` natural-gradient steps on the
    whole batch, each ``phi <- phi - eta d`` with ``d = F^-1 grad 0.5 E[(v - target)^2]`` and
    ``eta = min(max_step_size, sqrt(2 max_kl / d^T F d))``.

    :param policy: The actor-critic policy
    :param curvature: The critic's factors (their running averages go on from batch to batch)
    :param obs: All observations of the batch
    :param targets: All targets of the batch
    :param n_steps: Steps on the batch
    :param max_step_size: ``eta_max``
    :param max_kl: The trust region ``delta_v`` of each step
    :param time_feature: ``t / T`` of each observation, or ``None``
    :return: the mean step size as ``critic_step_size``
    """
    curvature.update(obs, time_feature)
    params = curvature.params
    sizes = []
    for _ in range(n_steps):
        loss = 0.5 * (predict_values_for_fit(policy, obs, time_feature) - targets).pow(2).mean()
        direction = curvature.solve(flat_grad(loss, params))
        quadratic = curvature.quadratic(direction)
        step = min(max_step_size, math.sqrt(2.0 * max_kl / quadratic)) if quadratic > 0 else 0.0
        with th.no_grad():
            assign_flat_parameters(params, flat_parameters(params) - step * direction)
        sizes.append(step)
    return {"critic_step_size": sum(sizes) / max(1, len(sizes))}
