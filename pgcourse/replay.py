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
  :meth:`ReplayBuffer.episodes` returns whole trajectories in order.

Two actions are kept.  ``actions`` is the action the environment executed (clipped to the action
space), which is what DDPG's critic Q(s, a) is trained on, as in Lillicrap et al. (2016), SB3,
CleanRL and Spinning Up.  ``drawn_actions`` is the action as the behaviour policy drew it, before
the clip, with its log-density ``log_probs`` under that policy: the stochastic value gradients
infer the policy noise of the real action from it, eta = (a - mu_theta(s)) / sigma, and SVG(1)
weights a transition by pi_theta(a|s) / beta(a|s), the current policy's density over the
behaviour's.  (For the SVGs the clip is part of the environment; the two actions differ only when
mu_theta(s) + noise leaves the action space.)
"""

import dataclasses

import gymnasium as gym
import numpy as np
import torch

FIELDS = ("obs", "actions", "rewards", "next_obs", "terminated", "truncated", "episode", "t",
          "drawn_actions", "log_probs")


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
    drawn_actions: torch.Tensor
    """The behaviour's action before the environment clipped it."""
    log_probs: torch.Tensor
    """log beta(drawn action | s), the behaviour policy's log-density of it."""


class ReplayBuffer:
    """A ring buffer of the last ``capacity`` transitions, sampled uniformly with its own seeded
    generator (the same seed and the same additions give the same minibatches).

    >>> buffer = ReplayBuffer(obs_dim=3, act_dim=1, capacity=100_000, seed=0)
    >>> buffer.add(obs, action, reward, next_obs, terminated, truncated, episode, t,
    ...            drawn_action, log_prob)
    >>> batch = buffer.sample(256)             # Transitions of shape (256, ...)
    """

    def __init__(self, obs_dim, act_dim, capacity, seed=None):
        self.capacity = int(capacity)
        self.rng = np.random.default_rng(seed)
        shapes = {"obs": (obs_dim,), "actions": (act_dim,), "next_obs": (obs_dim,),
                  "drawn_actions": (act_dim,)}
        dtypes = {"terminated": bool, "truncated": bool, "episode": np.int64, "t": np.int64}
        self.data = {k: np.zeros((self.capacity, *shapes.get(k, ())), dtype=dtypes.get(k, np.float32))
                     for k in FIELDS}
        self.size = 0
        self.next = 0  # where the next transition goes

    def __len__(self):
        return self.size

    def add(self, obs, action, reward, next_obs, terminated, truncated, episode=0, t=0,
            drawn_action=None, log_prob=0.0):
        """Store one transition (overwriting the oldest once the buffer is full); the drawn action
        is ``action`` unless given."""
        drawn_action = action if drawn_action is None else drawn_action
        values = (obs, action, reward, next_obs, terminated, truncated, episode, t, drawn_action, log_prob)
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
    """An exploration-noise hook: a -> a + sigma * (high - low) / 2 * N(0, I), with ``rng`` a
    seeded numpy Generator."""
    scale = sigma * (action_space.high - action_space.low) / 2.0

    def noise(action):
        return action + scale * rng.standard_normal(action.shape)

    return noise


class StepCollector:
    """Steps one environment a transition at a time and stores every transition in ``buffer``.

    ``step(behaviour)`` calls ``behaviour(s)`` (a float32 tensor of shape (obs_dim,), under
    ``torch.no_grad()``), which returns the drawn action, or ``(action, log_prob)`` with its
    log-density under the behaviour policy; the environment executes the action clipped to the
    action space, and both actions are stored.  ``step(None)`` takes a uniformly random action
    from the action space's seeded generator (the warm-up), whose log-density is
    -sum log(high - low).  Episodes restart by themselves; ``episode_returns`` lists the returns
    of the episodes that have finished and ``total_steps`` counts every transition.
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

    def _act(self, behaviour, noise):
        space = self.env.action_space
        if behaviour is None:
            return space.sample(), -float(np.log(space.high - space.low).sum())
        with torch.no_grad():
            drawn = behaviour(torch.as_tensor(self.obs, dtype=torch.float32))
        drawn, log_prob = drawn if isinstance(drawn, tuple) else (drawn, 0.0)
        drawn = drawn.numpy()
        return (drawn if noise is None else noise(drawn)), float(log_prob)

    def step(self, behaviour=None, noise=None):
        """Take one step; return ``(obs, action, reward, next_obs, terminated, truncated)`` with the
        executed action.  ``noise`` (optional) maps the behaviour's numpy action to the drawn one,
        e.g. :func:`gaussian_noise` on a deterministic policy (the log-density is then not known
        and stored as 0)."""
        drawn, log_prob = self._act(behaviour, noise)
        space = self.env.action_space
        action = np.clip(drawn, space.low, space.high) if isinstance(space, gym.spaces.Box) else drawn
        next_obs, reward, terminated, truncated, _ = self.env.step(action)
        self.buffer.add(self.obs, action, reward, next_obs, terminated, truncated, self.episode, self.t,
                        drawn, log_prob)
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
