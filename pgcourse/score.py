r"""Score-function and pathwise gradient estimators, and tools to measure their variance.

We want the gradient of an expectation whose *distribution* depends on the parameters,

    J(theta) = E_{x ~ p_theta}[f(x)].

Score-function (likelihood-ratio, REINFORCE) estimator
------------------------------------------------------
Because grad_theta p_theta(x) = p_theta(x) grad_theta log p_theta(x),

    grad J(theta) = E_{x ~ p_theta}[ (f(x) - b) grad_theta log p_theta(x) ]   for any constant b,

so with samples x_1..x_n ~ p_theta and scores g_i = grad_theta log p_theta(x_i):

    sample x_1, ..., x_n ~ p_theta                       (no gradient flows through sampling)
    g_i   <- grad_theta log p_theta(x_i)                 (per-sample score, by autodiff)
    f_i   <- f(x_i)                                      (f may be discontinuous, x may be discrete)
    b_i   <- baseline that does not depend on x_i        (0, a constant, or leave-one-out)
    g_hat <- (1/n) sum_i (f_i - b_i) g_i

Only log p_theta has to be differentiable in theta; f is only ever evaluated.

Pathwise (reparameterisation) estimator
---------------------------------------
When x = h(theta, eps) with eps ~ q independent of theta (``Distribution.rsample``) and f is
differentiable,

    grad J(theta) = E_eps[ grad_theta f(h(theta, eps)) ],

which needs f to be differentiable and x continuous; it often has a much lower variance.

Baselines and bias
------------------
A baseline b_i keeps the estimator unbiased as long as b_i is independent of x_i. The batch mean
(1/n) sum_j f_j contains f_i itself, so it biases the estimate: its expectation is exactly
(n-1)/n times the true gradient. This module therefore uses *leave-one-out* baselines, computed
from the other n-1 samples, which are unbiased (``baseline="mean"`` and ``baseline="optimal"``).

Shapes
------
``theta`` is a tensor of any shape P; gradients have shape P. ``dist_fn(theta)`` returns a
``torch.distributions.Distribution``; a sample x has shape ``batch_shape + event_shape`` and all
of its components together form one draw (log-probabilities are summed over ``batch_shape``).
``f`` maps a stack of n samples, shape ``(n,) + batch_shape + event_shape``, to n values ``(n,)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch
from torch.distributions import Distribution
from torch.func import grad, vmap

__all__ = [
    "sample",
    "per_sample_scores",
    "score_function_estimate",
    "score_function_gradient",
    "score_function_gradients",
    "pathwise_gradient",
    "optimal_constant_baseline",
    "leave_one_out_baseline",
    "EstimatorStats",
    "estimator_stats",
    "summarise_estimates",
    "softmax_score",
    "gaussian_score",
    "gaussian_log_std_score",
    "bernoulli_logistic_score",
]

DistFn = Callable[[torch.Tensor], Distribution]


# --------------------------------------------------------------------------------------------
# sampling and per-sample scores
# --------------------------------------------------------------------------------------------
def _as_seed(seed: int | torch.Generator | np.random.Generator | None) -> int | None:
    """Turn an int, a torch/numpy generator or None into an int seed (None = fresh entropy)."""
    if seed is None or isinstance(seed, (int, np.integer)):
        return None if seed is None else int(seed)
    if isinstance(seed, torch.Generator):
        return int(torch.randint(0, 2**62, (1,), generator=seed))
    if isinstance(seed, np.random.Generator):
        return int(seed.integers(0, 2**62))
    raise TypeError(f"seed must be an int, a torch.Generator or a numpy Generator, got {type(seed)}")


def sample(
    dist: Distribution,
    n_samples: int,
    seed: int | torch.Generator | np.random.Generator | None = None,
    reparameterized: bool = False,
) -> torch.Tensor:
    """Draw ``n_samples`` samples from ``dist`` reproducibly.

    torch.distributions sample from the global torch generator, so we fork it: the draw is a
    function of ``seed`` alone and the caller's global random state is left untouched.
    Returns a tensor of shape ``(n_samples,) + dist.batch_shape + dist.event_shape``; with
    ``reparameterized=True`` it uses ``rsample`` (gradients flow back to the parameters).
    """
    seed = _as_seed(seed)
    with torch.random.fork_rng(devices=[]):
        if seed is not None:
            torch.manual_seed(seed)
        if reparameterized:
            return dist.rsample((n_samples,))
        return dist.sample((n_samples,))


def per_sample_scores(dist_fn: Callable, theta, x: torch.Tensor, inputs: torch.Tensor | None = None):
    r"""The scores g_i = grad_theta log p_theta(x_i) of n given samples, shape ``(n,) + theta.shape``.

    Book: Chapter 2, section score-derivation-integral (the score); Chapter 2, section
    score-autodiff (by autodiff, for a network policy).

    ``x`` stacks the n samples along its first axis. Without ``inputs`` they share one
    distribution ``dist_fn(theta)``, and a sample, of shape ``batch_shape + event_shape``, is one
    draw (its log-probability is summed over ``batch_shape``). With ``inputs`` (n rows), sample i
    has its own distribution ``dist_fn(theta, inputs[i])``: for a policy, x_i = a_i and
    inputs[i] = s_i give g_i = grad_theta log pi_theta(a_i | s_i)
    (:func:`pgcourse.baselines.step_scores` calls this for a torch module). ``theta`` is a tensor,
    or a dict of named tensors such as a module's parameters; the scores then come as a dict of
    the same names, each with a leading axis of n.

    Stacked, the scores are the n x d Jacobian G of the n log-probabilities with respect to theta.
    A backward pass gives a vector-Jacobian product G^T v, a weighted sum of the rows, not the rows
    themselves (that would take n passes). ``torch.func.grad`` turns one sample's log-probability
    into its score, and ``torch.func.vmap`` maps that over the n samples with batched tensor
    operations, so all n rows come out of one vectorised pass. (The first call in a process
    loads torch's compiler stack, which takes a few seconds.)
    """
    detach = lambda t: torch.as_tensor(t).detach()  # noqa: E731
    theta = {k: detach(v) for k, v in theta.items()} if isinstance(theta, dict) else detach(theta)
    x = detach(x)

    def log_p(theta, x_i, *input_i):  # one sample is one draw: sum over the batch dimensions
        return dist_fn(theta, *input_i).log_prob(x_i).sum()

    if inputs is None:
        # one ordinary pass first: inside vmap, the check of torch.distributions that every x_i
        # is in the support would fail with an unhelpful message instead of its own
        dist_fn(theta).log_prob(x)
        return vmap(grad(log_p), in_dims=(None, 0))(theta, x)
    return vmap(grad(log_p), in_dims=(None, 0, 0))(theta, x, detach(inputs))


# --------------------------------------------------------------------------------------------
# baselines
# --------------------------------------------------------------------------------------------
def _squared_norms(scores: torch.Tensor) -> torch.Tensor:
    """||g_i||^2 for each of the n samples, summed over all components of theta."""
    return scores.reshape(scores.shape[0], -1).pow(2).sum(dim=1)


def optimal_constant_baseline(scores, f_values, per_parameter: bool = False):
    r"""The variance-minimising constant baseline, estimated from n samples.

    Book: Chapter 2, section score-baselines; Chapter 4, section baselines-optimal (the same
    formula with the trajectory scores grad log P(tau_i) and the returns R(tau_i):
    :func:`pgcourse.baselines.optimal_constant_baseline` is this function).

    With scores g_i (shape ``(n,) + P``) and values f_i (shape ``(n,)``):

        b* = sum_i ||g_i||^2 f_i / sum_i ||g_i||^2            (per_parameter=False, a scalar)

    minimises the trace of the covariance of (f - b) g. With ``per_parameter=True`` every
    component k of theta gets its own baseline b*_k = sum_i g_ik^2 f_i / sum_i g_ik^2 (shape P),
    which minimises each component's variance separately (so the trace too, at least as well).
    Numpy in -> numpy out, torch in -> torch out. Computed from the same samples it is used on,
    it slightly biases an estimate; see :func:`leave_one_out_baseline` for the unbiased version.
    """
    is_numpy = not isinstance(scores, torch.Tensor)
    g = torch.as_tensor(scores, dtype=torch.float64)
    f = torch.as_tensor(f_values, dtype=torch.float64)
    if per_parameter:
        squares = g.pow(2)  # (n, *P): g_ik^2
        f = f.reshape((-1,) + (1,) * (g.dim() - 1))
        b = (squares * f).sum(dim=0) / squares.sum(dim=0)
    else:
        squared_norms = _squared_norms(g)  # (n,): ||g_i||^2
        b = (squared_norms * f).sum() / squared_norms.sum()
    if is_numpy:
        return b.numpy() if per_parameter else float(b)
    return b.to(scores.dtype)


def leave_one_out_baseline(scores: torch.Tensor, f_values: torch.Tensor, kind: str = "mean") -> torch.Tensor:
    r"""Per-sample baselines b_i computed from the *other* n-1 samples (unbiased), shape ``(n,)``.

    ``kind="mean"``:    b_i = (sum_j f_j - f_i) / (n - 1)
    ``kind="optimal"``: b_i = (sum_j ||g_j||^2 f_j - ||g_i||^2 f_i) / (sum_j ||g_j||^2 - ||g_i||^2)

    Since b_i does not depend on x_i, E[(f_i - b_i) g_i] = E[f_i g_i] - E[b_i] E[g_i] and
    E[g_i] = 0, so no bias is introduced. (For the mean, (f_i - b_i) = n/(n-1) (f_i - f_bar):
    the leave-one-out estimate is the batch-mean estimate scaled up by n/(n-1), which exactly
    undoes its (n-1)/n shrinkage.)
    """
    n = f_values.shape[0]
    if n < 2:
        raise ValueError("a leave-one-out baseline needs at least 2 samples")
    if kind == "mean":
        return (f_values.sum() - f_values) / (n - 1)
    if kind == "optimal":
        squared_norms = _squared_norms(scores)
        num = (squared_norms * f_values).sum() - squared_norms * f_values
        den = squared_norms.sum() - squared_norms
        # den = 0 only if every other sample has a zero score: no information on b*, so fall
        # back to the leave-one-out mean (still independent of x_i, hence still unbiased)
        fallback = (f_values.sum() - f_values) / (n - 1)
        return torch.where(den > 0, num / den.clamp_min(torch.finfo(den.dtype).tiny), fallback)
    raise ValueError(f"unknown leave-one-out baseline kind {kind!r}; use 'mean' or 'optimal'")


# --------------------------------------------------------------------------------------------
# the estimators
# --------------------------------------------------------------------------------------------
def score_function_estimate(
    scores: torch.Tensor, f_values: torch.Tensor, baseline: None | float | str | torch.Tensor = None
) -> torch.Tensor:
    r"""g_hat = (1/n) sum_i (f_i - b_i) g_i from given scores ``(n,) + P`` and values ``(n,)``.

    ``baseline``: None (b = 0), a number (b constant), a tensor of per-sample baselines ``(n,)``,
    ``"mean"`` or ``"optimal"`` (the unbiased leave-one-out versions, see
    :func:`leave_one_out_baseline`). Returns a tensor of shape P.
    """
    scores = torch.as_tensor(scores)
    f_values = torch.as_tensor(f_values, dtype=scores.dtype).reshape(-1)
    if f_values.shape[0] != scores.shape[0]:
        raise ValueError(f"{scores.shape[0]} scores but {f_values.shape[0]} values of f")
    if baseline is None:
        b = torch.zeros_like(f_values)
    elif isinstance(baseline, str):
        b = leave_one_out_baseline(scores, f_values, kind=baseline)
    else:
        b = torch.as_tensor(baseline, dtype=scores.dtype).expand_as(f_values)
    weights = (f_values - b).reshape((-1,) + (1,) * (scores.dim() - 1))
    return (weights * scores).mean(dim=0)


def _draw(dist_fn: DistFn, theta: torch.Tensor, f: Callable, n_samples: int, seed):
    """Sample x_1..n ~ p_theta; return their scores g_i ``(n,) + P`` and values f(x_i) ``(n,)``."""
    theta = torch.as_tensor(theta).detach()
    x = sample(dist_fn(theta), n_samples, seed)
    scores = per_sample_scores(dist_fn, theta, x)
    f_values = torch.as_tensor(f(x), dtype=scores.dtype).reshape(-1)
    if f_values.shape[0] != n_samples:
        raise ValueError(f"f must return one value per sample: got {f_values.shape[0]} values for {n_samples} samples")
    return scores, f_values


def score_function_gradient(
    dist_fn: DistFn,
    theta: torch.Tensor,
    f: Callable[[torch.Tensor], torch.Tensor],
    n_samples: int,
    baseline: None | float | str = None,
    seed: int | torch.Generator | np.random.Generator | None = None,
) -> torch.Tensor:
    r"""Score-function estimate of grad_theta E_{x ~ p_theta}[f(x)] from ``n_samples`` draws.

    Parameters
    ----------
    dist_fn : theta -> torch Distribution p_theta (built from theta with differentiable ops).
    theta : tensor of shape P, the point at which the gradient is estimated.
    f : maps the stacked samples ``(n,) + batch_shape + event_shape`` to ``(n,)`` values. Any
        function: it is never differentiated (it may be discontinuous, x may be discrete).
    n_samples : number of samples n.
    baseline : None, a constant, ``"mean"`` (leave-one-out mean of f) or ``"optimal"``
        (leave-one-out estimate of sum ||g||^2 f / sum ||g||^2). All choices are unbiased.
    seed : int, torch.Generator or numpy Generator; the same seed gives the same samples.

    Returns a tensor of shape P (theta's dtype).
    """
    scores, f_values = _draw(dist_fn, theta, f, n_samples, seed)
    return score_function_estimate(scores, f_values, baseline)


def score_function_gradients(
    dist_fn: DistFn,
    theta: torch.Tensor,
    f: Callable[[torch.Tensor], torch.Tensor],
    n_samples: int,
    n_repeats: int,
    baseline: None | float | str = None,
    seed: int | torch.Generator | np.random.Generator | None = None,
) -> torch.Tensor:
    r"""``n_repeats`` independent score-function estimates, each from its own ``n_samples`` draws.

    The same estimator as :func:`score_function_gradient` (same arguments), repeated cheaply: one
    draw of ``n_repeats * n_samples`` samples is split into groups, so the scores are computed in
    one go, and each group gives one estimate (with its own leave-one-out baseline, if any).
    Returns a tensor of shape ``(n_repeats,) + P``; feed it to :func:`summarise_estimates`.
    """
    scores, f_values = _draw(dist_fn, theta, f, n_samples * n_repeats, seed)
    groups = zip(scores.split(n_samples), f_values.split(n_samples))
    return torch.stack([score_function_estimate(g, v, baseline) for g, v in groups])


def pathwise_gradient(
    dist_fn: DistFn,
    theta: torch.Tensor,
    f: Callable[[torch.Tensor], torch.Tensor],
    n_samples: int,
    seed: int | torch.Generator | np.random.Generator | None = None,
) -> torch.Tensor:
    r"""Pathwise (reparameterised) estimate (1/n) sum_i grad_theta f(h(theta, eps_i)).

    Needs ``dist_fn(theta).has_rsample`` (e.g. Normal, Independent Normal, Beta) and an f built
    from differentiable torch operations. Raises ``TypeError`` for distributions without a
    reparameterised sampler, such as Categorical or Bernoulli: use
    :func:`score_function_gradient` there. Shapes as in :func:`score_function_gradient`.
    """
    theta = torch.as_tensor(theta).detach().clone().requires_grad_(True)
    dist = dist_fn(theta)
    if not dist.has_rsample:
        raise TypeError(
            f"{type(dist).__name__} has no reparameterised sampler (has_rsample is False), so "
            "the pathwise estimator does not apply; discrete distributions such as Categorical "
            "or Bernoulli need the score-function estimator (score_function_gradient)."
        )
    x = sample(dist, n_samples, seed, reparameterized=True)
    values = f(x)
    if not isinstance(values, torch.Tensor) or not values.requires_grad:
        raise TypeError(
            "f(x) does not depend differentiably on x (no autograd graph): the pathwise "
            "estimator needs f built from differentiable torch operations"
        )
    (grad,) = torch.autograd.grad(values.reshape(-1).mean(), theta, allow_unused=True)
    return torch.zeros_like(theta).detach() if grad is None else grad


# --------------------------------------------------------------------------------------------
# measuring an estimator
# --------------------------------------------------------------------------------------------
@dataclass
class EstimatorStats:
    """Mean and spread of ``n_repeats`` independent estimates (tensors of the estimate's shape P).

    ``variance`` is per component (unbiased, ddof=1), ``total_variance`` its sum (the trace of
    the covariance), ``std_error`` the standard error of ``mean`` per component, ``estimates``
    the stacked estimates ``(n_repeats,) + P``.
    """

    mean: torch.Tensor
    variance: torch.Tensor
    total_variance: float
    std_error: torch.Tensor
    estimates: torch.Tensor
    n_repeats: int


def summarise_estimates(estimates) -> EstimatorStats:
    """Mean, per-component variance (ddof=1), total variance and standard error of stacked estimates.

    ``estimates`` has shape ``(n_repeats,) + P``: independent estimates of the same quantity.
    """
    estimates = torch.as_tensor(estimates, dtype=torch.float64)
    n_repeats = estimates.shape[0]
    if n_repeats < 2:
        raise ValueError("need at least 2 repeats to estimate a variance")
    variance = estimates.var(dim=0, unbiased=True)
    return EstimatorStats(
        mean=estimates.mean(dim=0),
        variance=variance,
        total_variance=float(variance.sum()),
        std_error=(variance / n_repeats).sqrt(),
        estimates=estimates,
        n_repeats=n_repeats,
    )


def estimator_stats(
    estimator: Callable[[int], torch.Tensor], n_repeats: int, seed: int | list[int] | None = 0
) -> EstimatorStats:
    """Call ``estimator(seed_k)`` for ``n_repeats`` independent seeds and summarise the estimates.

    ``estimator`` is any function of an integer seed returning an estimate (tensor or array); the
    seeds are spawned from ``seed`` (an int or a list of ints) with numpy's SeedSequence, so the
    whole measurement is reproducible and the repeats are independent.
    """
    if n_repeats < 2:
        raise ValueError("need at least 2 repeats to estimate a variance")
    seeds = np.random.SeedSequence(seed).generate_state(n_repeats)
    return summarise_estimates(
        torch.stack([torch.as_tensor(estimator(int(s)), dtype=torch.float64) for s in seeds])
    )


# --------------------------------------------------------------------------------------------
# analytic scores of the policy classes (no autograd)
# --------------------------------------------------------------------------------------------
def _to_torch(*arrays):
    """Float64 tensors for numpy or torch inputs; remembers whether to hand numpy back."""
    return_numpy = not any(isinstance(a, torch.Tensor) for a in arrays)
    dtype = next((a.dtype for a in arrays if isinstance(a, torch.Tensor) and a.is_floating_point()), torch.float64)
    # via numpy so that python floats become float64 (torch.as_tensor(0.7) would be float32)
    tensors = [a.detach() if isinstance(a, torch.Tensor) else torch.as_tensor(np.asarray(a)) for a in arrays]
    return tensors, return_numpy, dtype


def _out(x: torch.Tensor, return_numpy: bool, dtype: torch.dtype):
    return x.numpy() if return_numpy else x.to(dtype)


def softmax_score(theta, features, action):
    r"""Score of a softmax policy over features, grad_theta log pi_theta(a|s) = x(s,a) - E_pi[x(s,.)].

    pi_theta(a|s) = exp(theta^T x(s,a)) / sum_a' exp(theta^T x(s,a')).

    theta : (d,).  features : x(s, .) for every action, shape ``(..., n_actions, d)``.
    action : integer actions, shape ``(...)``.  Returns the scores, shape ``(..., d)``.
    Numpy in -> numpy out, torch in -> torch out. Computed in closed form, without autograd.
    """
    (theta, x, action), return_numpy, dtype = _to_torch(theta, features, action)
    theta, x = theta.double(), x.double()
    logits = x @ theta  # (..., n_actions)
    pi = torch.softmax(logits, dim=-1)  # stable: softmax subtracts the max logit
    expected_x = (pi.unsqueeze(-1) * x).sum(dim=-2)  # E_pi[x(s, .)], (..., d)
    index = action.long()[..., None, None].expand(*action.shape, 1, x.shape[-1])
    x_taken = x.gather(-2, index).squeeze(-2)  # x(s, a), (..., d)
    return _out(x_taken - expected_x, return_numpy, dtype)


def gaussian_score(mean_params, features, action, sigma):
    r"""Score of a Gaussian policy with linear mean, grad_theta log pi = (a - mu(s)) x(s) / sigma^2.

    pi_theta(a|s) = N(a; mu(s), sigma^2) with mu(s) = x(s)^T theta and a fixed sigma.

    Scalar actions: theta (d,), features (..., d), action (...) -> scores (..., d).
    Vector actions (diagonal Gaussian, mu(s) = x(s)^T theta with theta (d, k)): features
    (..., d), action (..., k), sigma a number or (k,) -> scores (..., d, k), entry [j, i] =
    (a_i - mu_i(s)) x_j(s) / sigma_i^2.
    Numpy in -> numpy out, torch in -> torch out. Computed in closed form, without autograd.
    """
    (theta, x, action, sigma), return_numpy, dtype = _to_torch(mean_params, features, action, sigma)
    theta, x, action, sigma = theta.double(), x.double(), action.double(), sigma.double()
    mu = x @ theta  # (...) or (..., k)
    if theta.dim() == 1:
        score = ((action - mu) / sigma**2).unsqueeze(-1) * x
    else:
        score = x.unsqueeze(-1) * ((action - mu) / sigma**2).unsqueeze(-2)
    return _out(score, return_numpy, dtype)


def gaussian_log_std_score(mean_params, features, action, sigma):
    r"""Score with respect to log sigma of the same Gaussian policy: (a - mu(s))^2 / sigma^2 - 1.

    Shapes as in :func:`gaussian_score`; the result has the shape of ``action`` (one entry per
    action dimension, for a state-independent log-std per dimension).
    """
    (theta, x, action, sigma), return_numpy, dtype = _to_torch(mean_params, features, action, sigma)
    mu = x.double() @ theta.double()
    score = (action.double() - mu) ** 2 / sigma.double() ** 2 - 1.0
    return _out(score, return_numpy, dtype)


def bernoulli_logistic_score(theta, features, action):
    r"""Score of a logistic Bernoulli policy, grad_theta log pi = (a - sigmoid(theta^T x(s))) x(s).

    pi_theta(a=1|s) = sigmoid(theta^T x(s)).  theta (d,), features (..., d), action in {0, 1}
    with shape (...).  Returns (..., d). Numpy in -> numpy out, torch in -> torch out.
    """
    (theta, x, action), return_numpy, dtype = _to_torch(theta, features, action)
    x = x.double()
    p = torch.sigmoid(x @ theta.double())
    return _out((action.double() - p).unsqueeze(-1) * x, return_numpy, dtype)
