"""The exact GAE moments of the random MDP (Chapter 6) against Monte Carlo rollouts."""

import numpy as np
import pytest

from pgcourse import returns
from pgcourse.random_mdp import RandomMDP, gae_moments


def monte_carlo_gae(mdp, critic, lam, M=4000, horizon=150, seed=0):
    """Sample mean and variance of GAE at step 0 for every (s, a), from M rollouts each."""
    S, A = mdp.S, mdp.A
    s0 = np.repeat(np.arange(S * A) // A, M)
    a0 = np.repeat(np.arange(S * A) % A, M)
    states, _, rewards, ended = mdp.rollouts(s0, a0, horizon, np.random.default_rng(seed))
    next_values = np.where(ended, 0.0, critic[states[1:]])
    adv = returns.gae(rewards, critic[states[:-1]], next_values, mdp.gamma, lam, episode_ends=ended)[0]
    adv = adv.reshape(S * A, M)
    return adv.mean(1).reshape(S, A), adv.var(1, ddof=1).reshape(S, A), M


@pytest.mark.parametrize("lam", [0.0, 0.6, 1.0])
def test_exact_gae_moments_match_sampling(lam):
    mdp = RandomMDP()
    critic = 0.5 * mdp.V + np.random.default_rng(3).normal(0, 0.5, mdp.S)
    mean, var = gae_moments(mdp, critic, lam)
    mc_mean, mc_var, M = monte_carlo_gae(mdp, critic, lam)
    assert np.all(np.abs(mc_mean - mean) < 5 * np.sqrt(var / M))
    assert np.allclose(mc_var, var, rtol=0.1)


def test_exact_critic_makes_gae_unbiased_for_the_advantage():
    mdp = RandomMDP()
    for lam in (0.0, 0.5, 1.0):
        mean, _ = gae_moments(mdp, mdp.V, lam)
        assert np.allclose(mean, mdp.Q - mdp.V[:, None])


def test_lam_one_mean_is_q_minus_critic_whatever_the_critic():
    mdp = RandomMDP()
    critic = np.random.default_rng(1).normal(size=mdp.S)
    mean, _ = gae_moments(mdp, critic, 1.0)
    assert np.allclose(mean, mdp.Q - critic[:, None])
