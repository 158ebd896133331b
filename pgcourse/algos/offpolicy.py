"""What the off-policy algorithms share: one environment stepped into a replay buffer, one loop.

DDPG, SVG(0) and SVG(1) (and TD3 and SAC) differ only in their networks and in ``update``::

    @dataclasses.dataclass
    class Config(OffPolicyConfig):
        ...                                          # the algorithm's own settings

    def train(env_id, config=Config(), seed=0):
        with OffPolicyRun("ddpg", env_id, config, seed) as run:
            actor, critic = run.make_actor(config.hidden), run.make_q(config.hidden)
            ...
            def update(batch):                       # a replay.Transitions minibatch
                ...                                  # one gradient step of each network
                return {"critic_loss": ..., "actor_loss": ...}

            behaviour = GaussianBehaviour(actor, config.noise_sigma * run.action_scale, run.generator)
            return replay_loop(run, behaviour, update, learner=actor)

:func:`replay_loop` is, until ``total_steps`` environment steps::

    if fewer than warmup_steps steps so far: a ~ U(action space)     (the seeded warm-up)
    else:                                    a ~ behaviour(s)
    step the environment with clip(a); store the transition in the replay buffer
    once warm: update(a minibatch of batch_size transitions)           (after every step)
    every log_every_steps steps: a row of the history, and an evaluation when one is due

SVG(inf), which learns from whole episodes rather than minibatches, uses the same run with
:meth:`OffPolicyRun.collect_episodes` in place of the loop.
"""

import contextlib
import dataclasses

import gymnasium as gym
import numpy as np
import torch

from pgcourse.algos.run import Run, RunConfig
from pgcourse.policies import QMLP, DeterministicMLP
from pgcourse.replay import ReplayBuffer, StepCollector


@dataclasses.dataclass
class OffPolicyConfig(RunConfig):
    """The settings every replay-buffer learner has; the defaults are for Pendulum-v1."""

    total_steps: int = 30_000
    """Environment steps to train for (the budget of the Pendulum goal, instead of 100,000)."""
    gamma: float = 0.99
    """Discount of the TD targets."""
    actor_lr: float = 1e-3
    """Adam step size of the actor (the policy, or its mean)."""
    critic_lr: float = 1e-3
    """Adam step size of the critic (and of SVG(1)'s model)."""
    batch_size: int = 128
    """Transitions per minibatch."""
    buffer_size: int = 100_000
    """Capacity of the replay buffer."""
    warmup_steps: int = 1_000
    """Uniformly random actions before learning starts."""
    xi: float = 0.005
    """Polyak rate of the target networks, phi' <- (1 - xi) phi' + xi phi."""
    noise_sigma: float = 0.1
    """Exploration noise, as a fraction of half the action range."""
    hidden: tuple = (64, 64)
    """Hidden layer widths of every network."""
    log_every_steps: int = 1_000
    """Environment steps per row of the history (there is one gradient step per environment step);
    keep ``eval_every_steps`` a multiple of it, since evaluations happen when a row is logged."""


class OffPolicyRun(Run):
    """One off-policy training run: a :class:`~pgcourse.algos.run.Run` whose experience is one
    environment, ``env``, stepped a transition at a time by ``collector`` into ``buffer``.

    Besides ``history``, ``steps``, ``done()`` and ``table()`` of every run, it has the sizes
    ``obs_dim``, ``act_dim``, the bounds ``action_low``/``action_high`` (numpy arrays) and, as
    float32 tensors, ``action_scale = (high - low) / 2`` and ``action_offset = (high + low) / 2``;
    ``generator`` is a torch generator seeded from the run's seed, for the exploration noise.
    """

    def __init__(self, name, env_id, config, seed):
        super().__init__(name, env_id, config, seed, num_envs=1)

    def open_environments(self, stack):
        self.env = gym.make(self.env_id)
        stack.callback(self.env.close)
        if not isinstance(self.env.action_space, gym.spaces.Box):
            raise ValueError(f"{self.name} needs a continuous (Box) action space")
        self.obs_dim = self.env.observation_space.shape[0]
        self.act_dim = self.env.action_space.shape[0]
        self.action_low, self.action_high = self.env.action_space.low, self.env.action_space.high
        self.action_scale = torch.as_tensor((self.action_high - self.action_low) / 2, dtype=torch.float32)
        self.action_offset = torch.as_tensor((self.action_high + self.action_low) / 2, dtype=torch.float32)
        self.generator = torch.Generator().manual_seed(self.seed + 1)
        self.buffer = ReplayBuffer(self.obs_dim, self.act_dim, self.buffer_capacity(), seed=self.seed)
        self.collector = StepCollector(self.env, self.buffer, seed=self.seed)
        self._episodes_logged = 0

    def buffer_capacity(self):
        """The replay buffer's size: ``config.buffer_size``, or, for a config without one (SVG(inf)),
        enough for ``episodes_per_iteration`` whole episodes."""
        if hasattr(self.config, "buffer_size"):
            return self.config.buffer_size
        return self.config.episodes_per_iteration * (self.env.spec.max_episode_steps or 1_000)

    def make_actor(self, hidden):
        """A deterministic policy mu_theta(s) = offset + scale * tanh(mlp(s)), inside the action box."""
        return DeterministicMLP(self.obs_dim, self.act_dim, hidden, action_scale=self.action_scale,
                                action_offset=self.action_offset)

    def make_q(self, hidden):
        """An action-value network Q_phi(s, a)."""
        return QMLP(self.obs_dim, self.act_dim, hidden)

    def log(self, row, learner):
        """Record one row; ``mean_return`` (NaN if none) and ``episodes`` count the episodes that
        finished since the last row.  Evaluates ``learner`` when an evaluation is due."""
        new = self.collector.episode_returns[self._episodes_logged:]
        self._episodes_logged = len(self.collector.episode_returns)
        episodes = {"mean_return": float(np.mean(new)) if new else np.nan, "episodes": len(new)}
        return super().log({**episodes, **row}, learner)

    def collect_episodes(self, n, behaviour):
        """Step ``behaviour`` until ``n`` more episodes have finished; return them, oldest first, as
        :class:`~pgcourse.replay.Transitions` in time order."""
        target = len(self.collector.episode_returns) + n
        while len(self.collector.episode_returns) < target:
            self.collector.step(behaviour)
        return self.buffer.episodes(n)


class GaussianBehaviour:
    """Exploration a = mean(s) + std * N(0, I), the noise from ``generator``; returns the drawn
    action and its log-density log N(a; mean(s), std^2) (the behaviour log-probability SVG(1)'s
    importance ratio needs).  ``std`` is a float or one entry per action dimension."""

    def __init__(self, mean, std, generator):
        self.mean, self.std, self.generator = mean, torch.as_tensor(std, dtype=torch.float32), generator

    def __call__(self, obs):
        mean = self.mean(obs)
        action = mean + self.std * torch.randn(mean.shape, generator=self.generator)
        log_prob = torch.distributions.Normal(mean, self.std).log_prob(action).sum(-1)
        return action, log_prob


def replay_loop(run, behaviour, update, learner):
    """Train until ``run.done()``; return ``(learner, history)``.

    Each environment step acts with ``behaviour`` (uniform random actions while ``run.steps <
    config.warmup_steps``) and stores the transition in ``run.buffer``; once warm, every step is
    followed by ``update(run.buffer.sample(batch_size))``.  A history row every
    ``log_every_steps`` steps has ``step``, ``mean_return`` and ``episodes`` (of the episodes that
    finished since the last row) and the mean of each key of the dicts ``update`` returned (absent
    during the warm-up); evaluations are of ``learner``, the deterministic policy.

    ``behaviour(obs)`` gets a tensor of shape (obs_dim,) under ``torch.no_grad()`` and returns the
    drawn action, or ``(action, log_prob)``; ``update(batch)`` gets a
    :class:`~pgcourse.replay.Transitions` and returns a dict of floats.
    """
    config = run.config
    while not run.done():
        results = []
        for _ in range(config.log_every_steps):
            learning = run.steps >= config.warmup_steps
            run.collector.step(behaviour if learning else None)
            if run.steps >= config.warmup_steps:
                results.append(update(run.buffer.sample(config.batch_size)))
        means = {key: float(np.mean([r[key] for r in results])) for key in (results[0] if results else {})}
        run.log(means, learner)
    return learner, run.table()


@contextlib.contextmanager
def frozen(*modules):
    """Turn off the gradient of ``modules``' parameters inside the block, and back on after it
    (also when the block raises), so that an actor's loss moves the actor only."""
    for module in modules:
        module.requires_grad_(False)
    try:
        yield
    finally:
        for module in modules:
            module.requires_grad_(True)
