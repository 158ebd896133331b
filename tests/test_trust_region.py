"""pgcourse.trust_region: CG against a direct solve, the FVP against an explicit Fisher matrix,
the natural step's KL, and the line search's acceptance rule."""

import numpy as np
import pytest
import torch
from torch.distributions import kl_divergence

from pgcourse import trust_region as tr
from pgcourse.policies import CategoricalMLP, GaussianMLP, LinearGaussian, LinearSoftmax


def random_spd(n, cond, seed):
    """A random symmetric positive-definite n x n matrix with condition number ``cond``."""
    g = torch.Generator().manual_seed(seed)
    q, _ = torch.linalg.qr(torch.randn(n, n, generator=g, dtype=torch.float64))
    eig = torch.logspace(0, np.log10(cond), n, dtype=torch.float64)
    return q @ torch.diag(eig) @ q.T


@pytest.mark.parametrize("n, cond", [(2, 1.0), (5, 10.0), (20, 100.0), (50, 1e3)])
def test_conjugate_gradient_matches_a_direct_solve(n, cond):
    A = random_spd(n, cond, seed=n)
    b = torch.randn(n, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    x = tr.conjugate_gradient(lambda v: A @ v, b, iters=4 * n, tol=1e-30)
    torch.testing.assert_close(x, torch.linalg.solve(A, b), rtol=1e-7, atol=1e-9)


def test_conjugate_gradient_is_exact_after_n_steps_on_a_small_system():
    # In exact arithmetic CG ends after n iterations; on a well-conditioned 3 x 3 system, 3 do.
    A = random_spd(3, 5.0, seed=7)
    b = torch.tensor([1.0, -2.0, 0.5], dtype=torch.float64)
    x = tr.conjugate_gradient(lambda v: A @ v, b, iters=3, tol=0.0)
    torch.testing.assert_close(A @ x, b)


def test_conjugate_gradient_stops_at_tol_and_starts_from_zero():
    A = torch.eye(4, dtype=torch.float64)
    calls = []
    x = tr.conjugate_gradient(lambda v: calls.append(1) or A @ v, torch.zeros(4, dtype=torch.float64))
    assert calls == [] and torch.all(x == 0)


def explicit_fisher(policy, obs):
    """F = mean over states of E_{a ~ pi}[score score^T], the expectation summed exactly over the
    actions of a categorical policy."""
    params = list(policy.parameters())
    n = sum(p.numel() for p in params)
    F = torch.zeros(n, n)
    for i in range(len(obs)):
        for a in range(policy(obs[:1]).logits.shape[-1]):
            d = policy(obs[i : i + 1])
            logp = d.log_prob(torch.tensor([a]))[0]
            s = tr.flat_grad(logp, params)
            F += d.probs[0, a].detach() * torch.outer(s, s)
    return F / len(obs)


def kl_hessian(policy, obs):
    """The Hessian of the mean KL(pi_old || pi_theta) at theta_old, by autograd on a flat vector."""
    theta0 = tr.flat_params(policy)
    old = tr.detached(policy(obs))

    H = torch.autograd.functional.hessian(
        lambda th: kl_divergence(old, torch.func.functional_call(policy, _unflatten(policy, th), (obs,))).mean(),
        theta0,
    )
    return H


def _unflatten(policy, theta):
    out, i = {}, 0
    for name, p in policy.named_parameters():
        out[name] = theta[i : i + p.numel()].view_as(p)
        i += p.numel()
    return out


def test_fvp_of_a_categorical_policy_equals_the_explicit_fisher_times_v():
    torch.manual_seed(0)
    policy = CategoricalMLP(3, 4, hidden=(5,))
    for p in policy.parameters():  # move away from the near-uniform initialisation
        p.data.normal_(0, 0.7)
    obs = torch.randn(6, 3)
    F = explicit_fisher(policy, obs)
    v = torch.randn(F.shape[0])
    torch.testing.assert_close(tr.fisher_vector_product(policy, obs, v), F @ v, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(tr.fisher_vector_product(policy, obs, v, damping=0.3), F @ v + 0.3 * v,
                               rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("make", [
    lambda: GaussianMLP(3, 2, hidden=(4,), log_std_init=-0.5),
    lambda: LinearGaussian(3, 2, std=0.7),
    lambda: CategoricalMLP(3, 3, hidden=(4,)),
    lambda: LinearSoftmax(4, 3),
])
def test_fvp_equals_the_hessian_of_the_mean_kl(make):
    torch.manual_seed(1)
    policy = make()
    for p in policy.parameters():
        p.data.normal_(0, 0.5)
    obs = torch.randn(5, 3, 4) if isinstance(policy, LinearSoftmax) else torch.randn(5, 3)
    H = kl_hessian(policy, obs)
    for seed in range(3):
        v = torch.randn(H.shape[0], generator=torch.Generator().manual_seed(seed))
        torch.testing.assert_close(tr.fisher_vector_product(policy, obs, v), H @ v, rtol=1e-4, atol=1e-5)


def test_fvp_of_a_gaussian_policy_equals_the_closed_form_fisher():
    # For a ~ N(theta^T x, sigma^2) with fixed sigma, F = mean_s x x^T / sigma^2 (per action dim).
    policy = LinearGaussian(3, 1, std=0.5)
    policy.mean.weight.data = torch.tensor([[0.3, -0.2, 1.0]])
    obs = torch.randn(7, 3, generator=torch.Generator().manual_seed(2))
    F = obs.T @ obs / len(obs) / 0.5**2
    v = torch.tensor([1.0, 2.0, -1.0])
    torch.testing.assert_close(tr.fisher_vector_product(policy, obs, v), F @ v, rtol=1e-5, atol=1e-6)


def test_fvp_leaves_the_policy_unchanged():
    policy = CategoricalMLP(3, 2, hidden=(4,))
    before = tr.flat_params(policy)
    tr.fisher_vector_product(policy, torch.randn(4, 3), torch.ones_like(before))
    assert torch.equal(tr.flat_params(policy), before)


def test_natural_step_lands_on_the_quadratic_kl_radius():
    A = random_spd(6, 20.0, seed=3)
    g = torch.randn(6, dtype=torch.float64, generator=torch.Generator().manual_seed(4))
    step, x = tr.natural_step(lambda v: A @ v, g, max_kl=0.02, cg_iters=30)
    torch.testing.assert_close(0.5 * step @ A @ step, torch.tensor(0.02, dtype=torch.float64))
    torch.testing.assert_close(x, torch.linalg.solve(A, g))


def test_flat_params_round_trip():
    policy = GaussianMLP(2, 1, hidden=(3,))
    theta = torch.arange(tr.flat_params(policy).numel(), dtype=torch.float32)
    tr.set_flat_params(policy, theta)
    assert torch.equal(tr.flat_params(policy), theta)
    # A module's own parameters come before its submodules': log sigma first.
    assert torch.equal(policy.log_std.data, theta[:1])


@pytest.mark.parametrize("improvement, kl, accepted", [
    (0.1, 0.005, True),     # better and inside the trust region
    (0.1, 0.01, True),      # on the boundary counts as inside
    (0.1, 0.0101, False),   # better but outside
    (0.0, 0.001, False),    # inside but no improvement
    (-0.1, 0.001, False),   # inside but worse
])
def test_line_search_acceptance_rule(improvement, kl, accepted):
    assert tr.line_search_accepts(improvement, kl, max_kl=0.01) is accepted


def test_line_search_halves_until_both_conditions_hold():
    # On a 1-D toy: improvement(s) = s - s^2 (positive only for 0 < s < 1), kl(s) = s^2.
    tried = []

    def evaluate(step):
        s = step.item()
        tried.append(s)
        return s - s**2, s**2

    step, n = tr.backtracking_line_search(evaluate, torch.tensor([8.0]), max_kl=0.3)
    # 8, 4, 2, 1 do not improve; 0.5 improves but KL 0.25 <= 0.3: accepted after 4 halvings.
    assert tried == [8.0, 4.0, 2.0, 1.0, 0.5] and n == 4 and step.item() == 0.5
    step, n = tr.backtracking_line_search(evaluate, torch.tensor([8.0]), max_kl=0.01)
    assert n == 7 and step.item() == 0.0625  # 0.125 improves but its KL 0.0156 > 0.01


def test_line_search_gives_up_with_the_zero_step():
    step, n = tr.backtracking_line_search(lambda s: (-1.0, 0.0), torch.tensor([1.0, 1.0]), 0.01,
                                          max_backtracks=5)
    assert n == 5 and torch.all(step == 0)
