"""
Reference computations that share no code with sb3_pg: the Fisher matrix from SB3's own forward
pass on a fresh copy of the network (plain autograd, one row of the Jacobian at a time) and the
closed-form Hessian of the KL; closed-form KL divergences.
"""

import torch as th
from torch.distributions import Bernoulli, Categorical, Normal


def _categorical_hessian(logits):
    p = logits.softmax(-1)
    return th.diag_embed(p) - th.einsum("si,sj->sij", p, p)


def masked_probabilities(logits, masks):
    """The categorical renormalised over the valid actions: ``p_i = m_i e^{z_i} / sum_j m_j e^{z_j}``."""
    weights = (logits - logits.max(-1, keepdim=True).values).exp() * masks
    return weights / weights.sum(-1, keepdim=True)


def _masked_categorical_hessian(masks):
    # The KL's Hessian in the logits of the renormalised categorical: diag(p) - p p^T, zero on invalid actions
    def hessian(logits):
        p = masked_probabilities(logits, masks)
        return th.diag_embed(p) - th.einsum("si,sj->sij", p, p)

    return hessian


def _output_blocks(policy, obs, masks=None):
    """
    The parameters of the distribution SB3's ``get_distribution`` builds, each with the Hessian
    of KL(old || new) with respect to it at new = old, per state, in closed form.

    :param masks: For an sb3-contrib maskable policy, ``(n_states, sum of choices)`` 0/1 masks:
        the Hessians are then those of each categorical renormalised over its valid actions
    :return: list of (tensor of shape (n_states, k), function mapping that tensor to the
        (n_states, k, k) Hessian)
    """
    built = policy.get_distribution(obs)  # without masks: the raw logits
    # sb3-contrib's MaskableMultiCategoricalDistribution keeps its list as ``distributions``
    distribution = built.distributions if getattr(built, "distributions", None) else built.distribution
    parts = distribution if isinstance(distribution, list) else [distribution]
    blocks = []
    start = 0
    for part in parts:
        if masks is not None:
            width = part.logits.shape[-1]
            blocks.append((part.logits, _masked_categorical_hessian(masks[:, start:start + width].to(part.logits.dtype))))
            start += width
        elif isinstance(part, Categorical):
            # KL = sum p0 (log p0 - log p); Hessian in the logits: diag(p) - p p^T
            blocks.append((part.logits, _categorical_hessian))
        elif isinstance(part, Bernoulli):
            # Per logit: p (1 - p)
            blocks.append((part.logits, lambda z: th.diag_embed(th.sigmoid(z) * (1 - th.sigmoid(z)))))
        elif isinstance(part, Normal):
            # In (mean, log std): 1 / sigma^2 and 2, no cross term
            log_std = part.scale.log()
            blocks.append((part.loc, lambda m, s=part.scale: th.diag_embed(s.detach() ** -2)))
            blocks.append((log_std, lambda u: th.diag_embed(2 * th.ones_like(u))))
        else:
            raise TypeError(type(part))
    return blocks


def fisher_oracle(policy, param_names, obs, masks=None):
    """
    ``v -> F v`` and the rows of the Jacobian, with ``F = J^T H J / n_states``: ``J`` the
    Jacobian of the distribution's parameters with respect to the named parameters (on a fresh
    copy of ``policy``, differentiated by plain autograd), ``H`` the closed-form KL Hessian.

    :param policy: An SB3 ActorCriticPolicy (not modified)
    :param param_names: Names in ``policy.named_parameters()``, in the order of the flat vectors
    :param obs: Observations (tensor or dict of tensors)
    :param masks: Action masks of a maskable policy's states (see :func:`_output_blocks`)
    :return: (function v -> F v, the explicit F when it is small enough, else None)
    """
    # A fresh network with the same weights (a deep copy would also copy SB3's cached
    # distribution); SB3's constructor parameters leave share_features_extractor out
    kwargs = {**policy._get_constructor_parameters(), "share_features_extractor": policy.share_features_extractor}
    clone = type(policy)(**kwargs)
    clone.load_state_dict(policy.state_dict())
    named = dict(clone.named_parameters())
    params = [named[name] for name in param_names]
    blocks = _output_blocks(clone, obs, masks)
    n_states = blocks[0][0].shape[0]
    rows, hessians = [], []
    for output, hessian_of in blocks:
        flat = output.reshape(n_states, -1)
        k = flat.shape[1]
        jacobian = th.zeros(n_states, k, sum(p.numel() for p in params))
        for i in range(n_states):
            for j in range(k):
                grads = th.autograd.grad(flat[i, j], params, retain_graph=True, allow_unused=True)
                pieces = [(th.zeros_like(p) if g is None else g).reshape(-1) for p, g in zip(params, grads, strict=True)]
                jacobian[i, j] = th.cat(pieces)
        rows.append(jacobian)
        hessians.append(hessian_of(flat.detach()).reshape(n_states, k, k))

    def product(vector):
        total = th.zeros_like(vector)
        for jacobian, hessian in zip(rows, hessians, strict=True):
            jv = th.einsum("skp,p->sk", jacobian, vector)
            total += th.einsum("skp,sk->p", jacobian, th.einsum("skl,sl->sk", hessian, jv)) / n_states
        return total

    n = rows[0].shape[-1]
    explicit = th.stack([product(e) for e in th.eye(n)], dim=1) if n <= 400 else None
    return product, explicit


def closed_form_kl(old, new):
    """
    KL(old || new) per state, summed over action dimensions, from the textbook formulas.

    :param old: a torch distribution (Categorical, Bernoulli, Normal) or a list of Categoricals
    :param new: the same kind
    :return: tensor (n_states,)
    """
    if isinstance(old, list):
        return sum(closed_form_kl(o, n) for o, n in zip(old, new, strict=True))
    if isinstance(old, Categorical):
        p, q = old.probs, new.probs
        return (p * (p.log() - q.log())).sum(-1)
    if isinstance(old, Bernoulli):
        p, q = old.probs, new.probs
        return (p * (p / q).log() + (1 - p) * ((1 - p) / (1 - q)).log()).sum(-1)
    if isinstance(old, Normal):
        m0, s0, m1, s1 = old.loc, old.scale, new.loc, new.scale
        return ((s1 / s0).log() + (s0**2 + (m0 - m1) ** 2) / (2 * s1**2) - 0.5).sum(-1)
    raise TypeError(type(old))


def explicit_fisher(policy, params, obs, masks=None):
    """The Fisher matrix of ``params`` from :func:`fisher_oracle` (of the masked distributions where ``masks`` is given)."""
    names = {id(p): name for name, p in policy.named_parameters()}
    return fisher_oracle(policy, [names[id(p)] for p in params], obs, masks)[1]
