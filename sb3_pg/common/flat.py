"""
Parameters as one flat vector: the gradient, the parameters and their update, as the policy
steps of VanillaPG, NPG and TRPO read and write them.
"""

from collections.abc import Sequence

import torch as th
from torch import nn


def flat_grad(output: th.Tensor, params: Sequence[nn.Parameter], retain_graph: bool = False) -> th.Tensor:
    """
    Gradient of a scalar with respect to ``params``, flattened into one vector.

    One ``autograd.grad`` call over all parameters (a loop per parameter is slower and gives
    the same result). Parameters the output does not depend on get zeros.

    :param output: Scalar tensor
    :param params: Parameters to differentiate with respect to
    :param retain_graph: Keep the graph for another backward pass
    :return: Flat gradient
    """
    grads = th.autograd.grad(output, list(params), retain_graph=retain_graph, allow_unused=True)
    return th.cat([(th.zeros_like(p) if g is None else g).reshape(-1) for p, g in zip(params, grads, strict=True)])


def flat_parameters(params: Sequence[nn.Parameter]) -> th.Tensor:
    """
    :param params: Parameters
    :return: A detached copy of the parameters, flattened into one vector
    """
    return th.cat([p.detach().reshape(-1) for p in params]).clone()


@th.no_grad()
def assign_flat_parameters(params: Sequence[nn.Parameter], flat: th.Tensor) -> None:
    """
    Write a flat vector into ``params`` in place (``copy_``, so optimizers and views stay valid).

    :param params: Parameters to overwrite
    :param flat: Flat vector with as many elements as ``params`` together
    """
    n_params = sum(p.numel() for p in params)
    if n_params != flat.numel():
        raise ValueError(f"flat vector has {flat.numel()} elements, the parameters {n_params}")
    offset = 0
    for param in params:
        n = param.numel()
        param.copy_(flat[offset : offset + n].view_as(param))
        offset += n


def flat_to_grads(params: Sequence[nn.Parameter], flat: th.Tensor) -> None:
    """
    Store a flat vector as the parameters' ``.grad`` (for a torch optimizer to step on).

    :param params: Parameters
    :param flat: Flat vector with as many elements as ``params`` together
    """
    pieces = th.split(flat, [p.numel() for p in params])
    for param, piece in zip(params, pieces, strict=True):
        param.grad = piece.view_as(param).clone()
