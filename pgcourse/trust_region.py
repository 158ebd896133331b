r"""The linear algebra of trust-region policy steps (Chapter 8): natural gradient, TRPO's step.

All functions work on *flat* parameter vectors, one 1-D torch tensor holding every parameter of
a policy in the order of ``policy.parameters()``.

TRPO maximises the surrogate L(theta) subject to a mean-KL radius delta.  With L linearised
(gradient g) and the mean KL replaced by its quadratic model (1/2) dtheta^T F dtheta, where F is
the Hessian of the mean KL at theta_old (which equals the Fisher matrix
E[grad log pi grad log pi^T]), the step is

    x      = F^{-1} g                      conjugate_gradient(Fv, g), never forming F
    dtheta = sqrt(2 delta / (x^T F x)) x   the largest step with (1/2) dtheta^T F dtheta = delta

followed by a backtracking line search on the true surrogate and the true mean KL, which the
quadratic model only approximates.
"""

import torch
from torch.distributions import kl_divergence
from torch.nn.utils import parameters_to_vector, vector_to_parameters

from pgcourse.policies import detached  # pi_theta_old; the one implementation is in policies

__all__ = [
    "flat_params",
    "set_flat_params",
    "flat_grad",
    "detached",
    "mean_kl",
    "conjugate_gradient",
    "fisher_vector_product",
    "natural_step",
    "line_search_accepts",
    "backtracking_line_search",
]


def flat_params(module):
    """All parameters of ``module`` as one detached 1-D tensor."""
    return parameters_to_vector(module.parameters()).detach().clone()


def set_flat_params(module, flat):
    """Write the 1-D tensor ``flat`` into the parameters of ``module`` (inverse of flat_params)."""
    with torch.no_grad():
        vector_to_parameters(flat, module.parameters())


def flat_grad(y, params, create_graph=False):
    """The gradient of the scalar ``y`` with respect to ``params``, flattened into one vector.

    Parameters that ``y`` does not depend on get zeros (a fixed part of a policy, say).
    """
    params = list(params)
    grads = torch.autograd.grad(y, params, create_graph=create_graph, allow_unused=True)
    return torch.cat([
        (torch.zeros_like(p) if g is None else g).reshape(-1) for g, p in zip(grads, params)
    ])


def mean_kl(old_dist, policy, obs):
    """The mean over ``obs`` of KL(pi_old(.|s) || pi_theta(.|s)), differentiable in theta."""
    return kl_divergence(old_dist, policy(obs)).mean()


def conjugate_gradient(Avp, b, iters=10, tol=1e-10):
    r"""Solve A x = b for a symmetric positive-definite A known only through ``Avp(v) = A v``.

    Each iteration makes the residual r = b - A x orthogonal to all earlier search directions,
    which are A-conjugate (p_i^T A p_j = 0 for i != j); in exact arithmetic it ends after at most
    dim(b) iterations.  Stops early once r^T r < ``tol``.  Starts from x = 0, so that a few
    iterations give a useful approximation of A^{-1} b (TRPO uses 10).
    """
    x = torch.zeros_like(b)
    r = b.clone()  # residual b - A x with x = 0
    p = r.clone()  # search direction
    rr = r @ r
    for _ in range(iters):
        if rr < tol:
            break
        Ap = Avp(p)
        alpha = rr / (p @ Ap)  # exact minimiser of the quadratic along p
        x = x + alpha * p
        r = r - alpha * Ap
        rr_new = r @ r
        p = r + (rr_new / rr) * p  # the next direction, A-conjugate to the previous ones
        rr = rr_new
    return x


def fisher_vector_product(policy, obs, v, damping=0.0):
    r"""(F + damping I) v, F the Hessian at theta = theta_old of the mean KL over ``obs``.

    KL(pi_old || pi_theta) has value 0 and gradient 0 at theta_old, and its Hessian there is the
    Fisher matrix E_a[grad log pi grad log pi^T] for each state.  Double backward: with
    g(theta) = grad_theta KL, the product F v is grad_theta (g^T v), one extra backward pass and
    never the dim(theta)^2 matrix.  ``policy`` is any policy of :mod:`pgcourse.policies` whose
    distribution :func:`detached` knows (categorical or Gaussian); ``v`` is a flat vector.
    """
    params = [p for p in policy.parameters()]
    obs = torch.as_tensor(obs, dtype=torch.float32)
    dist = policy(obs)
    kl = kl_divergence(detached(dist), dist).mean()
    grad_kl = flat_grad(kl, params, create_graph=True)
    Fv = flat_grad(grad_kl @ v, params)
    return Fv + damping * v


def natural_step(Fvp, g, max_kl, cg_iters=10):
    r"""TRPO's full step: x = F^{-1} g by conjugate gradient, scaled so that (1/2) s^T F s = delta.

    Returns ``(step, x)``.  ``Fvp(v)`` returns F v (with damping if wanted); ``g`` is the
    gradient of the surrogate.
    """
    x = conjugate_gradient(Fvp, g, iters=cg_iters)
    xFx = x @ Fvp(x)
    return torch.sqrt(2 * max_kl / xFx.clamp_min(1e-12)) * x, x


def line_search_accepts(improvement, kl, max_kl):
    """TRPO's acceptance rule: the surrogate must improve and the mean KL stay within delta."""
    return bool(improvement > 0 and kl <= max_kl)


def backtracking_line_search(evaluate, full_step, max_kl, shrink=0.5, max_backtracks=10):
    r"""Try ``full_step``, then ``shrink`` times it, ... until :func:`line_search_accepts`.

    ``evaluate(step)`` returns ``(improvement, kl)`` of the parameters theta_old + step: the
    surrogate's change L(theta_old + step) - L(theta_old) and the mean KL from pi_old.  Returns
    ``(step, n)`` with the accepted step and the number of halvings ``n``; if no fraction
    ``shrink^k``, k < max_backtracks, is accepted, the zero step and ``n = max_backtracks``
    (the policy stays where it was).
    """
    for n in range(max_backtracks):
        step = full_step * shrink**n
        improvement, kl = evaluate(step)
        if line_search_accepts(improvement, kl, max_kl):
            return step, n
    return torch.zeros_like(full_step), max_backtracks
