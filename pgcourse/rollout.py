"""Collecting experience from gymnasium environments.

Everything here is time-major: a segment of ``T`` steps from ``N`` parallel environments is a set
of arrays of shape ``(T, N, ...)``; whole episodes are concatenated into one stream of shape
``(T,)`` whose ``episode_ends`` mark the boundaries.

Two facts of gymnasium 1.x shape this module:

* A vector environment resets a finished sub-environment on the *next* call to ``step``
  ("next-step autoreset"): that call ignores the action and returns the first observation of the
  new episode with reward 0.  It is not a transition, and the collector does not record it.  gymnasium's other mode,
  same-step autoreset (``final_obs`` in ``infos``), would make every call a transition and this
  masking unnecessary, but CartPole's numpy-vectorised env implements only next-step autoreset;
  the ``SyncVectorEnv`` that same-step needs stepped CartPole-v1 3.4 times slower at 16 copies
  and 8 times slower at 64 (random actions, on a loaded machine), so the collector keeps the mask.
* ``terminated`` (the MDP reached a terminal state, V(s_{t+1}) = 0) and ``truncated`` (a time
  limit cut the episode, V(s_{t+1}) is not 0) are different.  Each transition keeps its real next
  observation ``next_obs`` -- the final observation when an episode ended -- so that a learner can
  bootstrap from V(final observation) after a truncation.
"""

import dataclasses
import math

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AutoresetMode


def make_vec_env(env_id, num_envs, **kwargs):
    """``num_envs`` copies of ``env_id`` as one vector env.

    gymnasium picks its numpy-vectorised implementation where there is one (CartPole-v1 steps all
    copies in one array operation) and a ``SyncVectorEnv`` otherwise.  Seeding happens at the
    first reset, which :class:`Collector` does.
    """
    return gym.make_vec(env_id, num_envs=num_envs, **kwargs)


@dataclasses.dataclass
class Batch:
    """Transitions, time-major.  ``values``/``next_values`` are set when a value function was given.

    ``next_values[t]`` is 0 where ``terminated[t]`` and V(next_obs[t]) otherwise, exactly the
    convention of :mod:`pgcourse.returns`.
    """

    obs: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    log_probs: np.ndarray
    next_obs: np.ndarray
    values: np.ndarray | None = None
    next_values: np.ndarray | None = None
    episode_returns: list = dataclasses.field(default_factory=list)
    episode_lengths: list = dataclasses.field(default_factory=list)

    @property
    def episode_ends(self):
        """True where an episode ended at step t, by termination or by truncation."""
        return self.terminated | self.truncated

    @property
    def num_steps(self):
        """The number of transitions in the batch."""
        return math.prod(self.rewards.shape)

    def flatten(self):
        """The same transitions with the (T, N) axes of every array merged into one axis of T*N
        steps, in the order of ``reshape`` (time-major: step t of env i is row t*N + i); a (T,)
        batch is returned unchanged.  For numpy and torch batches alike (see :meth:`to_torch`).

        The flat batch is what minibatches index and what a loss over all steps averages; the
        estimators of :mod:`pgcourse.returns` need the (T, N) batch, where time runs down the
        first axis.
        """
        lead = self.rewards.shape
        n = self.num_steps

        def merge(x):
            if x is None or not hasattr(x, "shape"):
                return x
            return x.reshape(n, *x.shape[len(lead):])

        return dataclasses.replace(
            self, **{f.name: merge(getattr(self, f.name)) for f in dataclasses.fields(self)}
        )

    def to_torch(self):
        """The same batch with every array as a torch tensor (float32 for floating-point data)."""

        def convert(x):
            if not isinstance(x, np.ndarray):
                return x
            t = torch.from_numpy(x)
            return t.float() if t.is_floating_point() else t

        return dataclasses.replace(
            self, **{f.name: convert(getattr(self, f.name)) for f in dataclasses.fields(self)}
        )


def _act(policy, obs, deterministic=False):
    """Actions and their log-probabilities for a batch of observations (no gradients)."""
    with torch.no_grad():
        obs_t = torch.as_tensor(obs, dtype=torch.float32)
        if not deterministic and hasattr(policy, "act"):
            action, log_prob = policy.act(obs_t)
            return action.numpy(), log_prob.numpy()
        out = policy(obs_t)
        if isinstance(out, torch.Tensor):  # a deterministic policy returns the action itself
            return out.numpy(), np.full(len(obs), np.nan, dtype=np.float32)
        action = out.mode if deterministic else out.sample()
        return action.numpy(), out.log_prob(action).numpy()


def _env_action(action_space, actions):
    """What the environment is given: Box actions clipped to the bounds (the log-prob is of the
    unclipped sample, which is what the policy drew)."""
    if isinstance(action_space, gym.spaces.Box):
        return np.clip(actions, action_space.low, action_space.high)
    return actions


class Collector:
    """Runs a policy in a vector environment and returns :class:`Batch` es.

    >>> collector = Collector(make_vec_env("CartPole-v1", 16), seed=0)
    >>> batch = collector.segment(policy, n_steps=128, value_fn=critic)   # (128, 16) arrays
    >>> episodes = collector.episodes(policy, n_episodes=16)              # (T,) stream

    ``total_steps`` counts every environment transition taken so far (the x-axis of a learning
    curve), including the few that a segment collects beyond its length and drops.

    ``seed`` seeds the environments only; the policy draws its actions from torch's generator,
    which a training run seeds (:class:`pgcourse.algos.run.Run`): outside one, call
    ``torch.manual_seed`` first for a reproducible batch.
    """

    def __init__(self, envs, seed=None):
        if isinstance(envs, gym.Env):
            single = envs
            envs = gym.vector.SyncVectorEnv([lambda: single])
        mode = envs.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
        if mode != AutoresetMode.NEXT_STEP:
            raise ValueError(f"envs must use gymnasium's default next-step autoreset, not {mode}")
        self.envs = envs
        self.num_envs = envs.num_envs
        self.total_steps = 0
        self._obs, _ = envs.reset(seed=seed)
        self._resetting = np.zeros(self.num_envs, dtype=bool)
        self._return = np.zeros(self.num_envs)
        self._length = np.zeros(self.num_envs, dtype=np.int64)

    def _step(self, policy):
        """One call to ``envs.step``: returns this step's arrays and the mask of real transitions."""
        obs = self._obs
        actions, log_probs = _act(policy, obs)
        next_obs, rewards, terminated, truncated, _ = self.envs.step(
            _env_action(self.envs.single_action_space, actions)
        )
        real = ~self._resetting  # a sub-env that was resetting took no transition
        self._resetting = terminated | truncated
        self._obs = next_obs

        self._return += rewards * real
        self._length += real
        ended = real & self._resetting
        finished = (self._return[ended].tolist(), self._length[ended].tolist())
        self._return[ended] = 0.0
        self._length[ended] = 0
        step = dict(obs=obs, actions=actions, rewards=rewards, terminated=terminated,
                    truncated=truncated, log_probs=log_probs, next_obs=next_obs)
        return step, real, ended, finished

    def _run(self, policy, enough):
        """Step until ``enough(real_counts, episode_counts)``; return step-major stacked arrays."""
        steps, reals = [], []
        real_count = np.zeros(self.num_envs, dtype=np.int64)
        episode_count = np.zeros(self.num_envs, dtype=np.int64)
        finished_returns, finished_lengths = [], []
        while not enough(real_count, episode_count):
            step, real, ended, (rets, lens) = self._step(policy)
            steps.append(step)
            reals.append(real)
            real_count += real
            episode_count += ended
            finished_returns += rets
            finished_lengths += lens
        self.total_steps += int(real_count.sum())
        stacked = {name: np.stack([step[name] for step in steps]) for name in steps[0]}
        return stacked, np.stack(reals), (finished_returns, finished_lengths)

    def segment(self, policy, n_steps, value_fn=None):
        """The next ``n_steps`` transitions of every sub-env, as ``(n_steps, num_envs, ...)`` arrays.

        Episodes continue across calls.  A sub-env that spent steps on autoresets lags behind the
        others, so the others may run a step or two past ``n_steps``; those extra transitions are
        dropped (the segment ends there and bootstraps from V(next_obs)).
        """
        stacked, real, (rets, lens) = self._run(policy, lambda count, _: count.min() >= n_steps)
        # Column i of the segment is the first n_steps real transitions of sub-env i.
        rows = np.stack([np.flatnonzero(real[:, i])[:n_steps] for i in range(self.num_envs)], axis=1)
        cols = np.arange(self.num_envs)
        fields = {name: array[rows, cols] for name, array in stacked.items()}
        batch = Batch(**fields, episode_returns=rets, episode_lengths=lens)
        return _add_values(batch, value_fn)

    def episodes(self, policy, n_episodes, value_fn=None):
        """``n_episodes`` whole episodes of the current policy, concatenated into ``(T,)`` arrays.

        All sub-envs are reset first, so every episode is run by ``policy`` from its start.  Each
        sub-env contributes its first episodes in turn, chosen by position and never by outcome:
        keeping the first episodes to *finish* would favour short episodes and bias the
        estimate.  ``n_episodes`` a multiple of ``num_envs`` wastes the least stepping.
        """
        self._obs, _ = self.envs.reset()
        self._resetting[:] = False
        self._return[:] = 0.0
        self._length[:] = 0
        quota = math.ceil(n_episodes / self.num_envs)
        stacked, real, _ = self._run(policy, lambda _, episodes: episodes.min() >= quota)

        # Split each sub-env's stream into episodes; take episode k of every env before k + 1.
        per_env = []
        for i in range(self.num_envs):
            rows = np.flatnonzero(real[:, i])
            ends = stacked["terminated"][rows, i] | stacked["truncated"][rows, i]
            bounds = np.flatnonzero(ends)[:quota] + 1
            per_env.append(np.split(rows[: bounds[-1]], bounds[:-1]))
        order = [(k, i) for k in range(quota) for i in range(self.num_envs)][:n_episodes]
        pieces = [(per_env[i][k], i) for k, i in order]
        fields = {name: np.concatenate([array[rows, i] for rows, i in pieces])
                  for name, array in stacked.items()}
        batch = Batch(**fields)
        batch.episode_lengths = [len(rows) for rows, _ in pieces]
        ends = np.cumsum(batch.episode_lengths)
        batch.episode_returns = np.add.reduceat(batch.rewards, np.r_[0, ends[:-1]]).tolist()
        return _add_values(batch, value_fn)


def _add_values(batch, value_fn):
    """Fill ``values`` and ``next_values`` with one batched pass of the value function.

    Inside an episode ``next_obs[t]`` is ``obs[t + 1]``, so V(s_{t+1}) is the next step's V(s_t)
    and is not computed twice. Only two kinds of next observation are not the next step's: the
    final observation where an episode ended at t (the next step starts a new episode), and
    those of the last step. They get their own values, except after a termination, where the
    next value is 0 whatever the critic says.
    """
    if value_fn is None or batch.num_steps == 0:
        return batch
    shape = batch.rewards.shape
    own = batch.episode_ends.copy()
    own[-1] = True
    own &= ~batch.terminated  # next observations that need a value of their own
    obs = batch.obs.reshape(batch.num_steps, *batch.obs.shape[len(shape):])  # one row per step
    with torch.no_grad():
        inputs = np.concatenate([obs, batch.next_obs[own]])
        v = value_fn(torch.as_tensor(inputs, dtype=torch.float32)).numpy()
    batch.values = v[: batch.num_steps].reshape(shape)
    next_values = np.zeros_like(batch.values)
    next_values[:-1] = batch.values[1:]  # V(s_{t+1}) = V(obs[t + 1]) inside an episode
    next_values[own] = v[batch.num_steps :]  # V(final observation) after a truncation; last step
    next_values[batch.terminated] = 0.0
    batch.next_values = next_values
    return batch


def evaluate(env, policy, n_episodes=20, seed=0, deterministic=True):
    """Mean return of ``n_episodes`` episodes, each run in its own sub-env from ``seed + i``.

    ``env`` is an env id or a vector env with ``n_episodes`` sub-envs.  With ``deterministic`` the
    policy takes its most probable action (the mean of a Gaussian).
    """
    envs = make_vec_env(env, n_episodes) if isinstance(env, str) else env
    if envs.num_envs != n_episodes:
        raise ValueError(f"env has {envs.num_envs} sub-envs; evaluate needs n_episodes={n_episodes}")
    obs, _ = envs.reset(seed=seed)
    returns = np.zeros(n_episodes)
    running = np.ones(n_episodes, dtype=bool)
    while running.any():
        actions, _ = _act(policy, obs, deterministic=deterministic)
        obs, rewards, terminated, truncated, _ = envs.step(_env_action(envs.single_action_space, actions))
        returns += np.where(running, rewards, 0.0)
        running &= ~(terminated | truncated)
    if isinstance(env, str):
        envs.close()
    return float(returns.mean())
