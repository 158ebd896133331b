"""pgcourse.algos.a2c: the loss, bootstrapping at time limits, learning, continuous actions."""

import gymnasium as gym
import numpy as np
import pytest
import torch

from pgcourse import algos, returns
from pgcourse.algos import a2c
from pgcourse.algos import run as run_module
from pgcourse.policies import GaussianMLP


class Clock(gym.Env):
    """Observation t / 10 at step t, reward 1, two actions that do nothing.

    ``end_at`` terminates the episode after that many steps; otherwise it runs until a
    time limit truncates it.
    """

    observation_space = gym.spaces.Box(0.0, 10.0, shape=(1,), dtype=np.float32)
    action_space = gym.spaces.Discrete(2)

    def __init__(self, end_at=None):
        self.end_at = end_at
        self.t = 0

    def _obs(self):
        return np.array([self.t / 10], dtype=np.float32)

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self._obs(), {}

    def step(self, action):
        self.t += 1
        terminated = self.end_at is not None and self.t >= self.end_at
        return self._obs(), 1.0, terminated, False, {}


gym.register("test/ClockTimeLimit-v0", entry_point=Clock, max_episode_steps=5)
gym.register("test/ClockTerminal-v0", entry_point=lambda: Clock(end_at=3), max_episode_steps=50)


def record_a2c_inputs(monkeypatch, env_id, n_iterations=3):
    """Run A2C on ``env_id`` and return, per iteration, the arguments of its advantage function
    together with the critic's value of the final observation at that moment."""
    critics = []

    class RecordedValueMLP(run_module.ValueMLP):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            critics.append(self)

    monkeypatch.setattr(run_module, "ValueMLP", RecordedValueMLP)  # the critic Run.make_critic builds
    calls = []

    def advantage_fn(rewards, values, next_values, gamma, lam, episode_ends):
        with torch.no_grad():
            v = {t: critics[0](torch.tensor([[t / 10]])).item() for t in range(6)}
        calls.append(dict(rewards=rewards, values=values, next_values=next_values,
                          episode_ends=episode_ends, v=v))
        return returns.gae(rewards, values, next_values, gamma, lam, episode_ends=episode_ends)

    config = a2c.Config(num_envs=2, n_steps=7, total_steps=2 * 7 * n_iterations, advantage_fn=advantage_fn)
    a2c.train(env_id, config, seed=0)
    assert len(calls) == n_iterations
    return calls


def test_truncation_bootstraps_from_the_final_observation(monkeypatch):
    """After a time limit the next value is V(final obs), not 0; inside an episode V(s_{t+1})."""
    calls = record_a2c_inputs(monkeypatch, "test/ClockTimeLimit-v0")
    for call in calls:
        ends, next_values, values = call["episode_ends"], call["next_values"], call["values"]
        assert ends.any(), "the 5-step time limit falls inside every 7-step segment"
        final_value = call["v"][5]  # the final observation of every episode is 5 / 10
        assert abs(final_value) > 1e-3  # so that "0" and "V(final obs)" are distinguishable
        np.testing.assert_allclose(next_values[ends], final_value, rtol=1e-5)
        # inside an episode, next_values[t] is values[t + 1]: the same state, the same critic
        inside = ~ends[:-1]
        np.testing.assert_allclose(next_values[:-1][inside], values[1:][inside], rtol=1e-5)


def test_termination_has_next_value_zero(monkeypatch):
    calls = record_a2c_inputs(monkeypatch, "test/ClockTerminal-v0")
    for call in calls:
        ends, next_values = call["episode_ends"], call["next_values"]
        assert ends.any()
        assert np.all(next_values[ends] == 0.0)
        assert np.all(next_values[~ends] != 0.0)


def test_loss_is_policy_term_plus_value_term_minus_entropy():
    torch.manual_seed(0)
    log_probs = torch.randn(6, 2, requires_grad=True)
    values = torch.randn(6, 2, requires_grad=True)
    advantages, targets, entropy = torch.randn(6, 2), torch.randn(6, 2), torch.rand(6, 2)
    loss = a2c.a2c_loss(log_probs, advantages, values, targets, entropy, value_coef=0.7, entropy_coef=0.1)
    expected = (-(log_probs * advantages).mean() + 0.7 * ((values - targets) ** 2).mean()
                - 0.1 * entropy.mean())
    torch.testing.assert_close(loss, expected)
    # The advantages and the targets are constants of the loss.
    advantages.requires_grad_(True)
    targets.requires_grad_(True)
    a2c.a2c_loss(log_probs, advantages, values, targets, entropy).backward()
    assert advantages.grad is None and targets.grad is None
    torch.testing.assert_close(log_probs.grad, -advantages.detach() / 12)


def test_registered_for_the_command_line():
    assert algos.get("a2c") is a2c
    config = a2c.Config()
    assert hasattr(config, "total_steps") and config.progress is None


def test_history_and_determinism():
    config = a2c.Config(total_steps=2_048, eval_every_steps=500, eval_episodes=4)
    _, h1 = a2c.train("CartPole-v1", config, seed=3)
    _, h2 = a2c.train("CartPole-v1", config, seed=3)
    for column in ("step", "mean_return", "wall_time", "policy_loss", "value_loss", "entropy",
                   "explained_variance", "eval_return"):
        assert column in h1.columns
    assert h1["step"].is_monotonic_increasing and h1["step"].iloc[-1] >= 2_048
    assert np.isnan(h1["eval_return"].iloc[0]) and not np.isnan(h1["eval_return"].iloc[3])
    for column in ("mean_return", "value_loss", "eval_return"):
        np.testing.assert_array_equal(h1[column], h2[column])


# With the defaults and evaluations every 8 iterations, the best evaluation return within 30k steps
# was at least 466 on each of the seeds 0-20 (first evaluation >= 475 after 9.5k-34k steps, median
# 16k); seed 1 gets there in under 10k steps, which keeps the test short.
LEARN_STEPS, LEARN_RETURN = 30_000, 400


@pytest.mark.parametrize("seed", [1])
def test_a2c_learns_cartpole(seed):
    config = a2c.Config(total_steps=LEARN_STEPS, eval_every_steps=1_000, stop_return=LEARN_RETURN)
    _, history = a2c.train("CartPole-v1", config, seed=seed)
    best = history["eval_return"].max()
    assert best >= LEARN_RETURN, f"best evaluation return {best:.1f} after {history['step'].iloc[-1]} steps"


def test_continuous_actions_on_pendulum():
    """Pendulum has no terminal state: every episode ends by truncation after 200 steps."""
    config = a2c.Config(total_steps=1_600, num_envs=4, n_steps=50, eval_every_steps=800, eval_episodes=2)
    policy, history = a2c.train("Pendulum-v1", config, seed=0)
    assert isinstance(policy, GaussianMLP)
    assert len(history) == 8
    assert np.isfinite(history[["policy_loss", "value_loss", "entropy"]].to_numpy()).all()
    assert history["episodes"].sum() == 8  # 4 envs x 400 steps / 200 steps per episode
    dist = policy(torch.zeros(5, 3))
    assert dist.sample().shape == (5, 1) and dist.log_prob(dist.sample()).shape == (5,)
