"""pgcourse.algos.vpg: advantages, solving CartPole-v1 with the defaults, continuous actions."""

import numpy as np
import pytest
import torch

from pgcourse import algos, returns
from pgcourse.algos import vpg
from pgcourse.policies import GaussianMLP
from pgcourse.rollout import Batch


def _batch():
    """Two episodes: [1, 1, 1] terminated, then [1, 1] truncated by a time limit."""
    T = 5
    batch = Batch(
        obs=np.zeros((T, 1), np.float32), actions=np.zeros(T, np.int64), rewards=np.ones(T),
        terminated=np.array([0, 0, 1, 0, 0], bool), truncated=np.array([0, 0, 0, 0, 1], bool),
        log_probs=np.zeros(T), next_obs=np.zeros((T, 1), np.float32),
    )
    batch.values = np.array([2.0, 1.5, 1.0, 3.0, 2.0])
    batch.next_values = np.array([1.5, 1.0, 0.0, 2.0, 10.0])  # V(final obs) = 10 after truncation
    return batch


def test_monte_carlo_advantages_are_reward_to_go_minus_value():
    batch = _batch()
    adv, targets = vpg.advantages_and_targets(batch, gamma=0.5, lam=None)
    G = np.array([1 + 0.5 + 0.25, 1 + 0.5, 1.0, 1 + 0.5, 1.0])  # no bootstrap: plain G_t
    np.testing.assert_allclose(targets, G)
    np.testing.assert_allclose(adv, G - batch.values)


def test_gae_advantages_bootstrap_after_truncation_only():
    batch = _batch()
    adv, targets = vpg.advantages_and_targets(batch, gamma=0.5, lam=1.0)
    # lam = 1: the discounted return with V(final obs) after the truncation, minus V(s_t)
    G = np.array([1.75, 1.5, 1.0, 1 + 0.5 * (1 + 0.5 * 10), 1 + 0.5 * 10])
    np.testing.assert_allclose(targets, G)
    np.testing.assert_allclose(adv, G - batch.values)
    adv, _ = vpg.advantages_and_targets(batch, gamma=0.5, lam=0.0)
    np.testing.assert_allclose(adv, returns.td_residuals(batch.rewards, batch.values,
                                                         batch.next_values, 0.5))


# With its defaults VPG first reaches a 20-episode deterministic evaluation of 475 on seeds 0-19
# after 5.8k-38k steps (benchmarks/cartpole_solve.py vpg --seeds 20; seed 0: 10.1k), so the 60k budget
# below holds with a wide margin, and the run is deterministic.
def test_vpg_defaults_solve_cartpole():
    config = vpg.Config(total_steps=60_000, eval_every_steps=1_000, stop_return=475)
    _, history = vpg.train("CartPole-v1", config, seed=0)
    assert history["eval_return"].max() >= 475, (
        f"best evaluation {history['eval_return'].max():.0f} after {history['step'].iloc[-1]} steps"
    )
    for column in ("step", "mean_return", "wall_time", "policy_loss", "value_loss", "entropy"):
        assert column in history.columns


# The Monte Carlo variant (A_t = G_t - V(s_t), lam=None) goes from a mean return of 14-31 in its
# first three batches to 76-368 in its last five after 15k steps, on seeds 0-19.
def test_monte_carlo_baseline_variant_learns():
    _, history = vpg.train("CartPole-v1", vpg.Config(total_steps=15_000, lam=None), seed=1)
    first, last = history["mean_return"].iloc[:3].mean(), history["mean_return"].iloc[-5:].mean()
    assert last > 50 and last > 2 * first, f"mean return {first:.1f} -> {last:.1f}"


def test_continuous_actions_on_pendulum():
    config = vpg.Config(total_steps=1_600, episodes_per_batch=2, num_envs=2)
    policy, history = vpg.train("Pendulum-v1", config, seed=0)
    assert isinstance(policy, GaussianMLP)
    assert len(history) == 4
    assert np.isfinite(history[["policy_loss", "value_loss", "mean_return"]].to_numpy()).all()
    dist = policy(torch.zeros(7, 3))
    assert dist.sample().shape == (7, 1) and dist.log_prob(dist.sample()).shape == (7,)


def test_registered_for_the_command_line():
    assert algos.get("vpg") is vpg
