"""Off-policy experience: a replay buffer and a collector that steps one environment at a time.

The off-policy learners of Chapter 9 (DDPG, SVG(0), SVG(1)) take a gradient step after every
environment step, on a minibatch drawn from everything seen so far; SVG(inf) differentiates
through whole recent episodes. So, unlike :mod:`pgcourse.rollout`, collection here is one step
at a time and every transition goes into a :class:`ReplayBuffer`.

Two things the buffer keeps that a learner needs:

* ``terminated`` and ``truncated`` apart.  The TD target r + gamma (1 - terminated) Q'(s', a')
  drops the bootstrap only at a real terminal state; after a time-limit truncation s' is an
  ordinary state and Q'(s', a') is bootstrapped as usual (Pendulum-v1 is never terminated, only
  truncated after 200 steps: treating that as termination teaches the critic a cliff that is
  not there).
* ``episode`` and ``t`` (which episode a transition belongs to and at which step), so that
  :meth:`ReplayBuffer.episodes` returns whole trajectories in order.  With the actions as the
  policy drew them (before the environment clips them), that is what SVG(inf) needs to infer the
  noise of the real trajectory: the policy noise z_t = (a_t - mu_theta(s_t)) / sigma and the
  dynamics noise zeta_t = s_{t+1} - f(s_t, a_t).
"""

import dataclasses

import gymnasium as gym
import numpy as np
import torch

FIELDS = ("obs", "actions", "rewards", "next_obs", "terminated", "truncated", "episode", "t")


@dataclasses.dataclass
class Transitions:
    """A minibatch as float32 torch tensors (``terminated``/``truncated`` as 0/1 floats)."""

    obs: torch.Tensor
    actions: torch.Tensor
    rewards: torch.Tensor
    next_obs: torch.Tensor
    terminated: torch.Tensor
    truncated: torch.Tensor
    episode: torch.Tensor
    t: torch.Tensor


class ReplayBuffer:
    """A ring buffer of the last ``capacity`` transitions, sampled uniformly with its own seeded
    generator (the same seed and the same additions give the same minibatches).

    >>> buffer = ReplayBuffer(obs_dim=3, act_dim=1, capacity=100_000, seed=0)
    >>> buffer.add(obs, action, reward, next_obs, terminated, truncated, episode, t)
    >>> batch = buffer.sample(256)             # Transitions of shape (256, ...)
    """

    def __init__(self, obs_dim, act_dim, capacity, seed=None):
        self.capacity = int(capacity)
        self.rng = np.random.default_rng(seed)
        shapes = {"obs": (obs_dim,), "actions": (act_dim,), "next_obs": (obs_dim,)}
        dtypes = {"terminated": bool, "truncated": bool, "episode": np.int64, "t": np.int64}
        self.data = {k: np.zeros((self.capacity, *shapes.get(k, ())), dtype=dtypes.get(k, np.float32))
                     for k in FIELDS}
        self.size = 0
        self.next = 0  # where the next transition goes

    def __len__(self):
        return self.size

    def add(self, obs, action, reward, next_obs, terminated, truncated, episode=0, t=0):
        """Store one transition (overwriting the oldest once the buffer is full)."""
        values = (obs, action, reward, next_obs, terminated, truncated, episode, t)
        for key, value in zip(FIELDS, values):
            self.data[key][self.next] = value
        self.next = (self.next + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def _batch(self, index):
        def convert(array):
            t = torch.from_numpy(array)
            return t if array.dtype == np.int64 else t.float()

        return Transitions(**{k: convert(self.data[k][index]) for k in FIELDS})

    def sample(self, batch_size):
        """``batch_size`` transitions drawn uniformly with replacement."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty buffer")
        return self._batch(self.rng.integers(0, self.size, size=batch_size))

    def episodes(self, n):
        """The last ``n`` complete episodes, oldest first, each as :class:`Transitions` in time order
        (an episode is complete when its last transition is terminated or truncated)."""
        order = (np.arange(self.size) + (self.next if self.size == self.capacity else 0)) % self.capacity
        ends = order[self.data["terminated"][order] | self.data["truncated"][order]]
        chosen = self.data["episode"][ends[-n:]] if n > 0 else []
        out = []
        for e in chosen:
            index = order[self.data["episode"][order] == e]
            if self.data["t"][index[0]] == 0:  # its start has not been overwritten
                out.append(self._batch(index))
        return out


def gaussian_noise(sigma, action_space, rng):
    """The exploration-noise hook of DDPG: a -> a + sigma * (high - low) / 2 * N(0, I).

    ``rng`` is a numpy Generator, so the noise is part of the seeded run.  (Lillicrap et al. used
    an Ornstein-Uhlenbeck process; uncorrelated Gaussian noise works as well and is simpler,
    as Fujimoto et al. 2018 found.)
    """
    scale = sigma * (action_space.high - action_space.low) / 2.0

    def noise(action):
        return action + scale * rng.standard_normal(action.shape)

    return noise


class StepCollector:
    """Steps one environment a transition at a time and stores every transition in ``buffer``.

    ``step(policy, noise=None)`` acts with ``noise(policy(s))`` (the exploration hook; the
    action is then clipped to the action space for the environment, but stored as drawn);
    ``step(None)`` takes a uniformly random action from the action space's seeded generator (the
    warm-up).  Episodes restart by themselves; ``episode_returns`` lists the returns of the
    episodes that have finished and ``total_steps`` counts every transition.
    """

    def __init__(self, env, buffer, seed=None):
        self.env = env
        self.buffer = buffer
        self.env.action_space.seed(seed)
        self.obs, _ = env.reset(seed=seed)
        self.total_steps = 0
        self.episode = 0
        self.t = 0
        self._return = 0.0
        self.episode_returns = []

    def step(self, policy, noise=None):
        """Take one step; return ``(obs, action, reward, next_obs, terminated, truncated)``."""
        if policy is None:
            action = self.env.action_space.sample()
        else:
            with torch.no_grad():
                action = policy(torch.as_tensor(self.obs, dtype=torch.float32)).numpy()
            if noise is not None:
                action = noise(action)
        space = self.env.action_space
        env_action = np.clip(action, space.low, space.high) if isinstance(space, gym.spaces.Box) else action
        next_obs, reward, terminated, truncated, _ = self.env.step(env_action)
        self.buffer.add(self.obs, action, reward, next_obs, terminated, truncated, self.episode, self.t)
        transition = (self.obs, action, reward, next_obs, terminated, truncated)
        self.total_steps += 1
        self.t += 1
        self._return += float(reward)
        if terminated or truncated:
            self.episode_returns.append(self._return)
            self._return, self.t = 0.0, 0
            self.episode += 1
            self.obs, _ = self.env.reset()
        else:
            self.obs = next_obs
        return transition
