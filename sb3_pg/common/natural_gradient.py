"""
Natural-gradient maths shared by NPG and TRPO (thesis chapters 3 and 4): Fisher-vector
products, conjugate gradient and the backtracking line search of Algorithm 4.
"""

import math
import threading
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass

import torch as th
import torch.autograd.forward_ad as forward_ad
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.type_aliases import PyTorchObs
from torch import nn
from torch.func import functional_call, vjp

from sb3_pg.common.flat import assign_flat_parameters, flat_parameters
from sb3_pg.common.policy_parts import actor_module, kl_per_state, torch_distribution


@dataclass
class ConjugateGradientResult:
    """Solution of a conjugate-gradient solve, with what it cost."""

    solution: th.Tensor
    residual_norm: float
    iterations: int


def conjugate_gradient(
    matrix_vector_product: Callable[[th.Tensor], th.Tensor],
    b: th.Tensor,
    max_iter: int = 15,
    residual_tol: float = 1e-10,
    preconditioner: Callable[[th.Tensor], th.Tensor] | None = None,
) -> ConjugateGradientResult:
    """
    Solve ``A x = b`` for a symmetric positive-definite ``A`` given only ``v -> A v``.

    Starts from ``x = 0`` (deterministic: no random start that would consume the global RNG).
    With ``preconditioner`` ``v -> M^-1 v`` (``M`` symmetric positive definite, close to ``A``),
    the preconditioned method: the same solution, in fewer products where ``M^-1 A`` is closer to
    the identity than ``A`` is.

    :param matrix_vector_product: Function computing ``A v``
    :param b: Right-hand side
    :param max_iter: Maximum number of iterations (products with ``A``)
    :param residual_tol: Stop once the squared residual norm falls below this
    :param preconditioner: Function computing ``M^-1 v``; ``None``: the identity (plain CG)
    :return: Solution, final residual norm ``||b - A x||`` and iterations used
    """
    if max_iter < 1:
        raise ValueError(f"max_iter must be >= 1, got {max_iter}")
    precondition = preconditioner if preconditioner is not None else (lambda v: v)
    x = th.zeros_like(b)
    residual = b.clone()
    preconditioned = precondition(residual)
    direction = preconditioned.clone()
    residual_dot = residual.dot(preconditioned)
    residual_sq = residual.dot(residual)
    iterations = 0
    while iterations < max_iter and residual_sq > residual_tol:
        a_direction = matrix_vector_product(direction)
        curvature = direction.dot(a_direction)
        if not th.isfinite(curvature) or curvature <= 0:
            # A is not positive definite along this direction: keep what was solved so far
            break
        alpha = residual_dot / curvature
        x += alpha * direction
        residual -= alpha * a_direction
        residual_sq = residual.dot(residual)
        preconditioned = precondition(residual)
        new_residual_dot = residual.dot(preconditioned)
        direction = preconditioned + (new_residual_dot / residual_dot) * direction
        residual_dot = new_residual_dot
        iterations += 1
    return ConjugateGradientResult(x, float(residual_sq.sqrt()), iterations)


#: torch's forward-mode AD has one dual level per process, not per thread: two threads in it at once
#: (Optuna's n_jobs > 1, a user's thread pool) fail with "Nested forward mode AD is not supported"
_FORWARD_AD = threading.Lock()


@contextmanager
def _native_recurrent_kernels(needed: bool) -> Iterator[None]:
    """
    oneDNN's (mkldnn's) CPU LSTM kernel has no forward-mode derivative: where ``needed`` (an actor
    with an ``nn.RNNBase``), torch's own kernel for the pass (the same function, to float rounding)
    """
    if not needed:
        yield
        return
    enabled = th.backends.mkldnn.enabled
    th.backends.mkldnn.enabled = False  # type: ignore[assignment]
    try:
        yield
    finally:
        th.backends.mkldnn.enabled = enabled


class FisherVectorProduct:
    """
    ``v -> (F + damping I) v``, with ``F`` the Hessian of the mean KL divergence
    ``mean_s KL(pi_old(.|s) || pi_theta(.|s))`` at ``theta = theta_old`` (thesis eq. 3.12),
    over the actor's parameters.

    Computed in Gauss-Newton form, ``F = J^T H J``: ``J`` is the Jacobian of the distribution's
    inputs (logits, mean, log std) with respect to the parameters and ``H`` the Hessian of the
    KL with respect to those inputs. At ``theta_old`` the KL's gradient vanishes, so this is the
    exact Hessian. ``J v`` is one forward-mode pass (torch's dual tensors, the forward-mode AD
    that ``torch.func.jvp`` runs on, without its transform's per-operation overhead: the same
    numbers, bit for bit, at 0.8x its time), ``J^T u`` reuses one recorded backward
    (``torch.func.vjp``), and ``H`` only involves the small output tensors.

    :param policy: The actor-critic policy, at ``theta_old``
    :param params: The actor's parameters (see :func:`~sb3_pg.common.policy_parts.actor_parameters`)
    :param obs: States over which the KL is averaged (what the policy's actor module reads)
    :param damping: Added multiple of the identity (``cg_damping``)
    """

    def __init__(self, policy: ActorCriticPolicy, params: Sequence[nn.Parameter], obs: PyTorchObs, damping: float = 0.0):
        self.damping = damping
        self.n_calls = 0
        # Each actor part once and nothing of the critic (see ActorModule)
        module = actor_module(policy)
        self._recurrent = any(isinstance(m, nn.RNNBase) for m in module.modules())
        names = {id(p): name for name, p in module.named_parameters()}
        self._names = [names[id(p)] for p in params]
        self._shapes = [p.shape for p in params]
        self._sizes = [p.numel() for p in params]
        # A copy: the parameters move in place after the products are set up
        primals = {name: p.detach().clone() for name, p in zip(self._names, params, strict=True)}

        def inputs_of(theta: dict[str, th.Tensor]) -> tuple[th.Tensor, ...]:
            # strict=False: only the actor's parameters are substituted, its buffers stay the module's
            return functional_call(module, theta, (obs,), strict=False)

        self._inputs_of = inputs_of
        self._primals = primals
        # vjp returns (outputs, pullback) without has_aux
        outputs, self._vjp = vjp(inputs_of, primals)[:2]
        # Output-level KL, differentiable twice with respect to the distribution's inputs
        self._outputs = tuple(o.detach().requires_grad_(True) for o in outputs)
        old = torch_distribution(policy, tuple(o.detach() for o in outputs))
        mean_kl = kl_per_state(old, torch_distribution(policy, self._outputs)).mean()
        self._kl_grads = th.autograd.grad(mean_kl, self._outputs, create_graph=True, allow_unused=True)

    def _jacobian_vector(self, vector: th.Tensor) -> tuple[th.Tensor, ...]:
        """``J v``: the distribution inputs' derivatives along ``vector``, by forward-mode AD."""
        tangents = self._unflatten(vector)
        with _FORWARD_AD, _native_recurrent_kernels(self._recurrent), forward_ad.dual_level():
            duals = {name: forward_ad.make_dual(primal, tangents[name]) for name, primal in self._primals.items()}
            outputs = self._inputs_of(duals)
            derivatives = [forward_ad.unpack_dual(output).tangent for output in outputs]
        # An output that does not depend on the parameters has none
        return tuple(th.zeros_like(o) if d is None else d for o, d in zip(self._outputs, derivatives, strict=True))

    def _unflatten(self, flat: th.Tensor) -> dict[str, th.Tensor]:
        pieces = th.split(flat, self._sizes)
        return {name: piece.view(shape) for name, piece, shape in zip(self._names, pieces, self._shapes, strict=True)}

    def _output_hessian_product(self, tangents: Sequence[th.Tensor]) -> tuple[th.Tensor, ...]:
        used = [(o, g, t) for o, g, t in zip(self._outputs, self._kl_grads, tangents, strict=True) if g is not None]
        products = th.autograd.grad(
            [g for _, g, _ in used],
            [o for o, _, _ in used],
            grad_outputs=[t for _, _, t in used],
            retain_graph=True,
            allow_unused=True,
        )
        by_output = {id(o): p for (o, _, _), p in zip(used, products, strict=True)}
        return tuple(
            th.zeros_like(o) if by_output.get(id(o)) is None else by_output[id(o)] for o in self._outputs
        )

    def __call__(self, vector: th.Tensor) -> th.Tensor:
        """
        :param vector: Flat vector over the actor's parameters
        :return: ``(F + damping I) vector``
        """
        self.n_calls += 1
        (product,) = self._vjp(self._output_hessian_product(self._jacobian_vector(vector)))
        flat = th.cat([product[name].reshape(-1) for name in self._names])
        return flat + self.damping * vector


@dataclass
class LineSearchResult:
    """
    Outcome of :func:`backtracking_line_search`: the step taken and what it changed. When no
    step was accepted the step taken is zero, and so are its improvements and its KL.
    """

    step: th.Tensor
    accepted: bool
    #: Shrinks applied to the full step before the accepted one (all ``max_iter - 1`` tried when none was)
    backtracks: int
    improvement: float
    expected_improvement: float
    kl: float

    @property
    def improvement_ratio(self) -> float:
        """Actual over expected (linear) surrogate improvement; 0 when the search failed (thesis Fig. 4.6)."""
        if not self.accepted or self.expected_improvement == 0.0:
            return 0.0
        return self.improvement / self.expected_improvement


def backtracking_line_search(
    params: Sequence[nn.Parameter],
    full_step: th.Tensor,
    gradient: th.Tensor,
    evaluate: Callable[[], tuple[float, float]],
    max_kl: float,
    accept_ratio: float = 0.1,
    shrinking_factor: float = 0.8,
    max_iter: int = 16,
) -> LineSearchResult:
    """
    Backtracking line search of the thesis's Algorithm 4.

    Tries ``theta_k + shrinking_factor^i * full_step`` for ``i = 0 .. max_iter - 1`` and keeps
    the first step whose surrogate improvement is at least ``accept_ratio`` times the
    improvement the linear model predicts, ``g^T (theta - theta_k)``, and whose mean KL is at
    most ``max_kl`` (Algorithm 4's penalty ``M * max(KL - delta, 0)`` with ``M`` large enough).
    If none qualifies the parameters are restored bit for bit and the step is zero.

    :param params: Parameters to move (in place)
    :param full_step: Step tried first
    :param gradient: Gradient of the surrogate objective at ``theta_k``
    :param evaluate: Called with the parameters moved; returns ``(improvement, mean_kl)``,
        the surrogate's gain over ``theta_k`` and the mean KL from ``theta_k``
    :param max_kl: Trust-region size ``delta``
    :param accept_ratio: ``epsilon`` of Algorithm 4
    :param shrinking_factor: Backtrack ratio ``alpha`` of Algorithm 4
    :param max_iter: Number of step sizes tried (Algorithm 4's ``U`` backtracks plus the full step)
    :return: The step taken, with diagnostics
    """
    original = flat_parameters(params)
    fraction = 1.0
    for i in range(max_iter):
        step = fraction * full_step
        assign_flat_parameters(params, original + step)
        improvement, kl = evaluate()
        expected = float(gradient.dot(step))
        finite = math.isfinite(improvement) and math.isfinite(kl)
        if finite and kl <= max_kl and improvement >= accept_ratio * expected:
            return LineSearchResult(step, True, i, improvement, expected, kl)
        fraction *= shrinking_factor
    assign_flat_parameters(params, original)
    return LineSearchResult(th.zeros_like(full_step), False, max_iter - 1, 0.0, 0.0, 0.0)
