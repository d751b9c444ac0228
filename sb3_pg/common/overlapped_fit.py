"""
The critic's fit of batch ``k`` run in a worker thread while batch ``k + 1`` is collected.

The batched rollout samples with the actor alone and needs the critic only after its last step
(for the batch's values and the timeout bootstraps), so the fit of batch ``k`` can run during
the steps of batch ``k + 1`` and give the same numbers as fitting first. The fit works on a
copy of the policy (its "shadow") with its own optimizer: the model's critic stays the one the
advantages of batch ``k`` were computed with until :meth:`OverlappedCriticFit.result` copies the
fitted parameters and the optimizer's state back, so anything that reads the model during the
rollout (a callback, an evaluation) sees one consistent critic, never one half fitted.

Exact where the policy's forward is neither random nor stateful in training mode (no dropout,
no batch norm: :func:`overlap_blocker`): torch's CPU kernels give the same result in any thread,
and the Adam fit's shuffles are drawn before it starts (:class:`~sb3_pg.common.critic.CriticBatch`).
"""

import copy
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

from stable_baselines3.common.policies import ActorCriticPolicy
from torch import nn

from sb3_pg.common.critic import CriticBatch, CriticFit
from sb3_pg.common.policy_parts import critic_parameters

#: Modules whose forward in training mode draws random numbers or updates running statistics
MODE_DEPENDENT_MODULES: tuple[type[nn.Module], ...] = (nn.modules.dropout._DropoutNd, nn.modules.batchnorm._NormBase)


def overlap_blocker(policy: ActorCriticPolicy, batched_rollout: bool) -> str | None:
    """
    :param policy: The actor-critic policy
    :param batched_rollout: Whether the rollout samples with the actor alone
    :return: why fitting the critic during the next rollout would not give the sequential
        result, or ``None`` where it does
    """
    if not batched_rollout:
        return "batched_rollout=False runs the policy's critic at every step of the rollout"
    for name, module in policy.named_modules():
        if isinstance(module, MODE_DEPENDENT_MODULES):
            return (f"the policy's {name or 'module'} is a {type(module).__name__}, random or stateful in training mode, "
                    f"so a fit beside the rollout would not repeat the sequential result")
    return None


class OverlappedCriticFit:
    """
    One critic fit at a time in a worker thread, on a copy of the policy.

    :param policy: The model's policy (its critic receives each fit's result)
    :param critic_fit: The model's :class:`~sb3_pg.common.critic.CriticFit` (its optimizer
        receives the fitted state); a copy of it fits the shadow
    """

    def __init__(self, policy: ActorCriticPolicy, critic_fit: CriticFit):
        self.policy = policy
        self.critic_fit = critic_fit
        self._shadow: ActorCriticPolicy | None = None
        self._shadow_fit: CriticFit | None = None
        self._executor: ThreadPoolExecutor | None = None
        self._pending: Future | None = None

    @property
    def pending(self) -> bool:
        """Whether a fit was submitted and its result not yet taken."""
        return self._pending is not None

    def _shadow_parts(self) -> tuple[ActorCriticPolicy, CriticFit]:
        if self._shadow is None or self._shadow_fit is None:
            # The action distribution is shared, not copied: a value fit never reads it (and gSDE's
            # holds non-leaf tensors, which deepcopy refuses)
            self._shadow = copy.deepcopy(self.policy, memo={id(self.policy.action_dist): self.policy.action_dist})
            fit = self.critic_fit
            self._shadow_fit = CriticFit(self._shadow, fit.value_fitter, fit.learning_rate_schedule, fit.n_updates)
        return self._shadow, self._shadow_fit

    def submit(self, batch: CriticBatch) -> None:
        """Start fitting the critic to ``batch`` from the model's current critic and optimizer state."""
        if self._pending is not None:
            raise RuntimeError("a critic fit is already running: take its result first")
        shadow, shadow_fit = self._shadow_parts()
        # The actor too: a shared features extractor is read by the critic's forward
        shadow.load_state_dict(self.policy.state_dict())
        shadow.set_training_mode(True)
        shadow_fit.optimizer.load_state_dict(copy.deepcopy(self.critic_fit.optimizer.state_dict()))
        if self._executor is None:
            self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="sb3pg-critic-fit")
        self._pending = self._executor.submit(shadow_fit.fit_batch, batch)

    def result(self) -> dict[str, Any] | None:
        """
        Wait for the running fit, copy its critic and optimizer state into the model's.

        :return: the fit's logs (as :meth:`CriticFit.fit` returns them), ``None`` where none was running
        """
        if self._pending is None:
            return None
        future, self._pending = self._pending, None
        logs = future.result()  # re-raises the fit's exception here
        shadow, shadow_fit = self._shadow_parts()
        for mine, fitted in zip(critic_parameters(self.policy), critic_parameters(shadow), strict=True):
            mine.data.copy_(fitted.data)
        self.critic_fit.optimizer.load_state_dict(copy.deepcopy(shadow_fit.optimizer.state_dict()))
        return logs

    def close(self) -> None:
        """Stop the worker thread, after the running fit ends (call :meth:`result` first: a fit not taken is lost)."""
        if self._executor is not None:
            self._executor.shutdown(wait=True)
        self._executor, self._pending = None, None
