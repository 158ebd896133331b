"""Collection keeps terminated and truncated apart and never records an autoreset step."""

import gymnasium as gym
import numpy as np
import pytest
import torch

from pgcourse.policies import CategoricalMLP, ValueMLP
from pgcourse.rollout import Batch, Collector, evaluate, make_vec_env


class CountingEnv(gym.Env):
    """Observation = (episode id, step within episode); reward = 10 * episode id + step.

    Episode k terminates after ``lengths[k]`` steps; a time limit of 5 truncates longer ones.
    Knowing every value in advance lets the tests check each recorded transition exactly.
    """

    observation_space = gym.spaces.Box(0.0, 1000.0, shape=(2,), dtype=np.float32)
    action_space = gym.spaces.Discrete(2)

    def __init__(self, lengths=(3, 7, 2, 4, 9, 1, 5, 6)):
        self.lengths = lengths
        self.episode = -1

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.episode += 1
        self.t = 0
        return self._obs(), {}

    def _obs(self):
        return np.array([self.episode, self.t], dtype=np.float32)

    def step(self, action):
        reward = 10.0 * self.episode + self.t
        self.t += 1
        terminated = self.t >= self.lengths[self.episode % len(self.lengths)]
        return self._obs(), reward, terminated, False, {}


def counting_envs(num_envs):
    return gym.vector.SyncVectorEnv(
        [lambda: gym.wrappers.TimeLimit(CountingEnv(), max_episode_steps=5) for _ in range(num_envs)]
    )


def policy():
    torch.manual_seed(0)
    return CategoricalMLP(2, 2, (8,))


def check_transitions(batch):
    """Every transition is (episode e, step t) -> (e, t+1) with the env's reward: no reset steps."""
    obs, next_obs = batch.obs.reshape(-1, 2), batch.next_obs.reshape(-1, 2)
    np.testing.assert_array_equal(next_obs[:, 0], obs[:, 0])
    np.testing.assert_array_equal(next_obs[:, 1], obs[:, 1] + 1)
    np.testing.assert_array_equal(batch.rewards.reshape(-1), 10 * obs[:, 0] + obs[:, 1])


def test_segment_shapes_and_continuity():
    collector = Collector(counting_envs(3), seed=0)
    first = collector.segment(policy(), n_steps=6)
    second = collector.segment(policy(), n_steps=6)
    for batch in (first, second):
        assert batch.obs.shape == (6, 3, 2) and batch.rewards.shape == (6, 3)
        check_transitions(batch)
    # Lengths 3, 7 -> truncated at 5, 2, ...: episode 0 terminates at t=2, episode 1 is truncated.
    assert first.terminated[2, 0] and not first.truncated[2, 0]
    ends = np.flatnonzero(np.concatenate([first.episode_ends[:, 0], second.episode_ends[:, 0]]))
    np.testing.assert_array_equal(ends, [2, 7, 9])
    truncated = np.concatenate([first.truncated[:, 0], second.truncated[:, 0]])
    np.testing.assert_array_equal(np.flatnonzero(truncated), [7])
    # The final observation of the truncated episode is kept, not the next episode's first one.
    np.testing.assert_array_equal(second.next_obs[1, 0], [1, 5])


def test_total_steps_counts_transitions_not_resets():
    collector = Collector(counting_envs(2), seed=0)
    batch = collector.segment(policy(), n_steps=10)
    assert collector.total_steps >= batch.num_steps
    assert collector.total_steps <= batch.num_steps + 2 * 3  # at most one dropped step per reset


def test_episodes_are_whole_and_unbiased_by_length():
    collector = Collector(counting_envs(2), seed=0)
    batch = collector.episodes(policy(), n_episodes=5)
    assert batch.obs.ndim == 2 and batch.rewards.ndim == 1
    check_transitions(batch)
    starts = np.r_[0, np.flatnonzero(batch.episode_ends)[:-1] + 1]
    np.testing.assert_array_equal(batch.obs[starts, 1], 0)  # each episode starts at its reset
    assert batch.episode_ends[-1] and batch.episode_ends.sum() == 5
    # episodes() resets first, so each sub-env starts at its episode 1 (lengths 7 -> 5 by the time
    # limit, 2, 4); they come in turn: env 0, env 1, env 0, env 1, env 0.
    assert batch.episode_lengths == [5, 5, 2, 2, 4]
    assert batch.truncated.sum() == 2
    assert batch.episode_returns == [
        float(batch.rewards[s : s + n].sum()) for s, n in zip(starts, batch.episode_lengths)
    ]


class CountingCritic(ValueMLP):
    """A critic that counts the observations it is evaluated on."""

    evaluated = 0

    def forward(self, obs):
        self.evaluated += len(obs)
        return super().forward(obs)


@pytest.mark.parametrize("layout", ["segment", "episodes"])
def test_next_values_bootstrap_after_truncation_only(layout):
    torch.manual_seed(0)
    critic = CountingCritic(2, (8,))
    collector = Collector(counting_envs(2), seed=0)
    if layout == "segment":
        collector.segment(policy(), n_steps=5)  # start the next segment inside episodes
        batch = collector.segment(policy(), n_steps=12, value_fn=critic)
    else:
        batch = collector.episodes(policy(), n_episodes=6, value_fn=critic)
    own = int((batch.truncated & ~batch.terminated).sum() + (~batch.episode_ends[-1]).sum())
    # one value per step, plus the final observations of truncated episodes and the open ends
    assert critic.evaluated == batch.num_steps + own
    with torch.no_grad():
        v_next = critic(torch.as_tensor(batch.next_obs)).numpy()
        v = critic(torch.as_tensor(batch.obs)).numpy()
    np.testing.assert_allclose(batch.values, v, rtol=1e-6)
    np.testing.assert_array_equal(batch.next_values[batch.terminated], 0.0)
    np.testing.assert_allclose(batch.next_values[~batch.terminated], v_next[~batch.terminated], rtol=1e-6)
    assert batch.truncated.any() and (batch.next_values[batch.truncated] != 0).all()
    assert batch.terminated.any() and (~batch.episode_ends).any()


def test_cartpole_vector_env_matches_its_statistics():
    envs = make_vec_env("CartPole-v1", 4)
    collector = Collector(envs, seed=1)
    batch = collector.segment(policy_for_cartpole(), n_steps=200)
    assert batch.obs.shape == (200, 4, 4)
    assert batch.terminated.any()
    # Each finished episode's recorded length matches the rewards (1 per step) recorded for it.
    assert sum(batch.episode_lengths) <= collector.total_steps
    assert all(r == n for r, n in zip(batch.episode_returns, batch.episode_lengths))


def policy_for_cartpole():
    torch.manual_seed(0)
    return CategoricalMLP(4, 2)


def test_same_seed_same_batch():
    a = Collector(make_vec_env("CartPole-v1", 4), seed=3)
    b = Collector(make_vec_env("CartPole-v1", 4), seed=3)
    torch.manual_seed(5)
    x = a.segment(policy_for_cartpole(), 50)
    torch.manual_seed(5)
    y = b.segment(policy_for_cartpole(), 50)
    np.testing.assert_array_equal(x.obs, y.obs)
    np.testing.assert_array_equal(x.actions, y.actions)


def test_continuous_actions_are_clipped_for_the_env_only():
    torch.manual_seed(0)
    from pgcourse.policies import GaussianMLP

    pol = GaussianMLP(3, 1, log_std_init=1.5)  # wide: many samples fall outside [-2, 2]
    batch = Collector(make_vec_env("Pendulum-v1", 2), seed=0).segment(pol, 20)
    assert batch.actions.shape == (20, 2, 1)
    assert (np.abs(batch.actions) > 2).any()  # the recorded action is the policy's own sample


def test_evaluate_uses_the_mode():
    mean_return = evaluate("CartPole-v1", policy_for_cartpole(), n_episodes=5, seed=0)
    assert 8 <= mean_return <= 500


def test_batch_to_torch():
    batch = Collector(counting_envs(2), seed=0).segment(policy(), n_steps=4)
    t = batch.to_torch()
    assert isinstance(t, Batch) and isinstance(t.obs, torch.Tensor) and t.obs.dtype == torch.float32
    assert t.terminated.dtype == torch.bool


def test_rejects_other_autoreset_modes():
    envs = gym.vector.SyncVectorEnv(
        [lambda: CountingEnv()], autoreset_mode=gym.vector.AutoresetMode.SAME_STEP
    )
    with pytest.raises(ValueError, match="autoreset"):
        Collector(envs, seed=0)
