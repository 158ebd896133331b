"""pgcourse.baselines: the baselines of Chapter 4 leave the gradient's mean alone and cut its variance."""

import functools

import numpy as np
import pytest
import torch

from pgcourse import baselines, returns
from pgcourse.policies import CategoricalMLP
from pgcourse.rollout import Collector, make_vec_env


# ----------------------------------------------------------------------------- hand examples


def test_constant_baseline_is_the_mean():
    assert baselines.constant_baseline(np.array([1.0, 2.0, 6.0])) == pytest.approx(3.0)
    assert baselines.constant_baseline(torch.tensor([1.0, 2.0, 6.0])) == pytest.approx(3.0)


def test_time_baseline_averages_over_running_episodes():
    # three episodes of lengths 3, 1, 2; G_t of each, time-major stream
    G = np.array([6.0, 5.0, 3.0, 4.0, 8.0, 2.0])
    ends = np.array([0, 0, 1, 1, 0, 1], dtype=bool)
    b = baselines.time_baseline(G, ends)
    # t=0: (6 + 4 + 8) / 3, t=1: (5 + 2) / 2, t=2: 3 / 1
    expected = np.array([6.0, 3.5, 3.0, 6.0, 6.0, 3.5])
    np.testing.assert_allclose(b, expected)
    bt = baselines.time_baseline(torch.tensor(G, dtype=torch.float32), torch.tensor(ends))
    assert isinstance(bt, torch.Tensor) and bt.dtype == torch.float32
    np.testing.assert_allclose(bt.numpy(), expected)


def test_optimal_constant_baseline_formula_and_minimum():
    rng = np.random.default_rng(0)
    g = rng.normal(size=(50, 3)) * np.array([1.0, 3.0, 0.2])
    R = rng.normal(size=50) + 2.0 * np.abs(g[:, 1])
    w = (g**2).sum(axis=1)
    b = baselines.optimal_constant_baseline(g, R)
    assert b == pytest.approx((w * R).sum() / w.sum())
    per = baselines.optimal_constant_baseline(g, R, per_parameter=True)
    np.testing.assert_allclose(per, (g**2 * R[:, None]).sum(0) / (g**2).sum(0))

    # b* minimises the second moment sum_i |g_i|^2 (R_i - b)^2 of the estimator's terms.
    def second_moment(b):
        return (w * (R - b) ** 2).sum()

    for delta in (-1.0, -0.01, 0.01, 1.0):
        assert second_moment(b) < second_moment(b + delta)


def test_value_baseline_fits_a_regression():
    rng = np.random.default_rng(1)
    obs = rng.normal(size=(512, 3)).astype(np.float32)
    target = 2.0 * obs[:, 0] - obs[:, 1] + 0.5
    vb = baselines.ValueBaseline(3, hidden=(32,), lr=1e-2, epochs=40, minibatch_size=64, seed=0)
    before = np.mean((vb(obs) - target) ** 2)
    vb.fit(obs, target)
    after = np.mean((vb(obs) - target) ** 2)
    assert after < 0.05 * before, f"regression did not fit: mse {before:.3f} -> {after:.3f}"
    assert isinstance(vb(torch.as_tensor(obs)), torch.Tensor)


def test_step_scores_match_autograd():
    torch.manual_seed(0)
    policy = CategoricalMLP(4, 2, hidden=(8,))
    obs = torch.randn(5, 4)
    actions = torch.tensor([0, 1, 1, 0, 1])
    scores = baselines.step_scores(policy, obs, actions)
    for t in range(5):
        policy.zero_grad()
        policy(obs[t : t + 1]).log_prob(actions[t : t + 1]).sum().backward()
        expected = torch.cat([p.grad.reshape(-1) for p in policy.parameters()])
        torch.testing.assert_close(scores[t], expected)
    ends = np.array([0, 1, 0, 0, 1], dtype=bool)
    g = baselines.episode_gradients(policy, obs, actions, ends, np.ones(5), chunk=2)
    np.testing.assert_allclose(g[0], scores[:2].sum(0).numpy(), rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(g[1], scores[2:].sum(0).numpy(), rtol=1e-5, atol=1e-7)


# ----------------------------------------------------------------------------- statistics

# A fixed, non-uniform CartPole policy; baselines are fitted on one batch of episodes and
# measured on another, independent one, so that each baseline is a fixed function of the
# state (or of the time index) on the measured batch and the estimator is exactly unbiased.
# On seeds 0-19: the largest |z| over all parameters and the three baselines was 4.0; each
# baseline's trace of covariance was 0.12-0.65 of the plain reward-to-go's (value: at most 0.62);
# the action-dependent control below reached |z| of 23.7 or more.
Z_LIMIT = 5.0


@functools.lru_cache(maxsize=None)  # both statistical tests use the same batches
def _batches(seed, n_fit=200, n_eval=400):
    torch.manual_seed(seed)
    policy = CategoricalMLP(4, 2, hidden=(16,))
    torch.nn.init.normal_(policy.logits[-1].weight, std=0.5)
    collector = Collector(make_vec_env("CartPole-v1", 8), seed=seed)
    return policy, collector.episodes(policy, n_fit), collector.episodes(policy, n_eval)


def _time_index(ends):
    ids = np.concatenate([[0], np.cumsum(ends[:-1])])
    starts = np.flatnonzero(np.r_[True, np.diff(ids) > 0])
    return np.arange(len(ends)) - starts[ids]


def _fitted_baselines(fit, evaluation, seed):
    """Each baseline, fitted on ``fit``, evaluated at every step of ``evaluation``: name -> (T,)."""
    G_fit = returns.reward_to_go(fit.rewards, 1.0, fit.episode_ends)
    vb = baselines.ValueBaseline(4, hidden=(32,), lr=1e-2, epochs=20, seed=seed)
    vb.fit(fit.obs, G_fit)
    table = np.zeros(600)  # b_t of the fit batch, looked up by the time index of each step
    t_fit = _time_index(fit.episode_ends)
    table[t_fit] = baselines.time_baseline(G_fit, fit.episode_ends)
    T = len(evaluation.rewards)
    return {
        "constant": np.full(T, baselines.constant_baseline(G_fit)),
        "time": table[_time_index(evaluation.episode_ends)],
        "value": vb(evaluation.obs).astype(np.float64),
    }


def _z_scores(per_episode):
    """z = mean / standard error, for every parameter (coordinates with zero variance skipped)."""
    m = len(per_episode)
    std = per_episode.std(axis=0, ddof=1)
    keep = std > 0
    return per_episode.mean(axis=0)[keep] / (std[keep] / np.sqrt(m))


@pytest.mark.parametrize("seed", [0])
def test_baselines_leave_the_mean_gradient_unchanged_and_reduce_variance(seed):
    policy, fit, evaluation = _batches(seed)
    b = _fitted_baselines(fit, evaluation, seed)
    G = returns.reward_to_go(evaluation.rewards, 1.0, evaluation.episode_ends)
    names = list(b)
    # The baseline's own term sum_t grad log pi(a_t|s_t) b_t, and the full estimators, per episode.
    psi = np.stack([b[n] for n in names] + [G] + [G - b[n] for n in names], axis=1)
    g = baselines.episode_gradients(policy, evaluation.obs, evaluation.actions,
                                    evaluation.episode_ends, psi)
    k = len(names)
    for i, name in enumerate(names):
        z = np.abs(_z_scores(g[i]))
        assert z.max() < Z_LIMIT, f"{name} baseline shifts the mean gradient (max |z| = {z.max():.1f})"
    trace_plain = g[k].var(axis=0, ddof=1).sum()
    for i, name in enumerate(names):
        trace = g[k + 1 + i].var(axis=0, ddof=1).sum()
        assert trace < trace_plain, f"{name} baseline did not reduce the variance"
    # The state-value baseline removes the most.
    assert g[-1].var(axis=0, ddof=1).sum() < 0.75 * trace_plain


def test_an_action_dependent_baseline_is_detected_as_biased():
    """The z-test above has power: b = 20 * a_t depends on the action and shifts the mean."""
    policy, _, evaluation = _batches(0)
    g = baselines.episode_gradients(policy, evaluation.obs, evaluation.actions,
                                    evaluation.episode_ends, 20.0 * evaluation.actions)
    assert np.abs(_z_scores(g)).max() > 2 * Z_LIMIT
