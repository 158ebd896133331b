"""pgcourse.algos.vpg: advantages, solving CartPole-v1 with the defaults, continuous actions."""

import gymnasium as gym
import numpy as np
import pytest
import torch

from pgcourse import algos, returns
from pgcourse.algos import vpg
from pgcourse.algos.onpolicy import advantages_and_targets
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


def test_monte_carlo_advantages_bootstrap_after_truncation_only():
    """Algorithm 5 follows the package's rule: G_t stops after a termination, and after a
    truncation adds the discounted V(final obs) for the rewards the time limit cut off."""
    batch = _batch()
    adv, targets = advantages_and_targets(batch, gamma=0.5, lam=None)
    G = np.array([1 + 0.5 + 0.25, 1 + 0.5, 1.0, 1 + 0.5 * (1 + 0.5 * 10), 1 + 0.5 * 10])
    np.testing.assert_allclose(targets, G)
    np.testing.assert_allclose(adv, G - batch.values)
    # lam = 1 (GAE) telescopes to the same Monte Carlo advantage, since next_values[t] = values[t+1]
    # inside the episodes of this batch, as for one critic
    np.testing.assert_allclose(advantages_and_targets(batch, 0.5, lam=None)[0],
                               advantages_and_targets(batch, 0.5, lam=1.0)[0])


def test_gae_advantages_bootstrap_after_truncation_only():
    batch = _batch()
    adv, targets = advantages_and_targets(batch, gamma=0.5, lam=1.0)
    # lam = 1: the discounted return with V(final obs) after the truncation, minus V(s_t)
    G = np.array([1.75, 1.5, 1.0, 1 + 0.5 * (1 + 0.5 * 10), 1 + 0.5 * 10])
    np.testing.assert_allclose(targets, G)
    np.testing.assert_allclose(adv, G - batch.values)
    adv, _ = advantages_and_targets(batch, gamma=0.5, lam=0.0)
    np.testing.assert_allclose(adv, returns.td_residuals(batch.rewards, batch.values,
                                                         batch.next_values, 0.5))


class Clock(gym.Env):
    """Observation t / 10 at step t, reward 1; only the time limit of 5 steps ends an episode."""

    observation_space = gym.spaces.Box(0.0, 10.0, shape=(1,), dtype=np.float32)
    action_space = gym.spaces.Discrete(2)

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.array([0.0], dtype=np.float32), {}

    def step(self, action):
        self.t += 1
        return np.array([self.t / 10], dtype=np.float32), 1.0, False, False, {}


gym.register("test/VpgClock-v0", entry_point=Clock, max_episode_steps=5)


def test_monte_carlo_training_bootstraps_at_the_time_limit(monkeypatch):
    """The targets vpg fits (lam=None) end every truncated episode with gamma * V(final obs)."""
    fits = []

    class RecordedBaseline(vpg.ValueBaseline):
        def fit(self, obs, targets):
            with torch.no_grad():
                v_final = self.net(torch.tensor([[0.5]])).item()  # the critic that made the batch
            fits.append((np.asarray(targets), v_final))
            return super().fit(obs, targets)

    monkeypatch.setattr(vpg, "ValueBaseline", RecordedBaseline)
    gamma = 0.9
    config = vpg.Config(total_steps=30, episodes_per_batch=2, num_envs=2, gamma=gamma, lam=None)
    vpg.train("test/VpgClock-v0", config, seed=0)
    assert len(fits) == 3
    k = np.arange(5)
    for targets, v_final in fits:
        assert abs(v_final) > 1e-3  # so that 0 and V(final obs) are told apart
        G = (1 - gamma ** (5 - k)) / (1 - gamma) + gamma ** (5 - k) * v_final
        np.testing.assert_allclose(targets, np.tile(G, 2), rtol=1e-5)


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


# The Monte Carlo variant (A_t = G_t - V(s_t), lam=None, bootstrapping at the time limit) goes from
# a mean return of 14-31 in its first three batches to 76-363 in its last five after 15k steps, on
# seeds 0-19.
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
