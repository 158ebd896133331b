r"""Deep deterministic policy gradient (DDPG, Lillicrap et al. 2015).

The deterministic policy gradient of Silver et al. (2014), with a learned critic: for a
deterministic policy a = mu_theta(s),

    grad_theta J = E_{s ~ replay}[ grad_a Q_phi(s, a) |_{a = mu_theta(s)}  grad_theta mu_theta(s) ],

the pathwise derivative of the critic's value through the action.  It learns off-policy from a
replay buffer, so it takes one gradient step per environment step.

Pseudocode::

    initialise the actor mu_theta, the critic Q_phi, targets theta' <- theta, phi' <- phi
    for each environment step (total_steps of them):
        if fewer than warmup_steps steps so far: a ~ U(action space)        (seeded warm-up)
        else: a = mu_theta(s) + sigma * (high - low) / 2 * N(0, I)          (exploration noise)
        step the environment with clip(a); store (s, a, r, s', terminated, truncated)
        once warm-up is over, take a minibatch of batch_size transitions and
            y      = r + gamma (1 - terminated) Q_phi'(s', mu_theta'(s'))       (no gradient)
            critic: one Adam step on mean (Q_phi(s, a) - y)^2
            actor:  one Adam step on -mean Q_phi(s, mu_theta(s))               (phi held fixed)
            targets: phi' <- (1 - xi) phi' + xi phi,  theta' <- (1 - xi) theta' + xi theta

Only ``terminated`` stops the bootstrap: a time-limit truncation (Pendulum-v1 ends every
episode so, after 200 steps) is not the end of the MDP, and Q'(s', .) is still the value of s'.

The defaults are tuned for Pendulum-v1 to learn in few environment steps and few seconds: small
networks (64-64), a short random warm-up (1,000 steps), a large step size for the critic; see
``benchmarks/vs_sb3_ddpg.py`` for the comparison with Stable-Baselines3.
"""

import contextlib
import copy
import dataclasses

import gymnasium as gym
import numpy as np
import torch

from pgcourse.algos.run import RunConfig, torch_scope
from pgcourse.history import History, PolicyEvaluation
from pgcourse.policies import DeterministicMLP, QMLP, polyak_update
from pgcourse.replay import ReplayBuffer, StepCollector, gaussian_noise

DEFAULT_ENV = "Pendulum-v1"


@dataclasses.dataclass
class Config(RunConfig):
    """Settings of DDPG; the defaults are for Pendulum-v1 (see the module docstring).  The
    settings every algorithm has (``eval_every_steps``, ``eval_episodes``, ``stop_return``,
    ``progress``) come from :class:`pgcourse.algos.run.RunConfig`."""

    total_steps: int = 30_000
    """Environment steps to train for (the budget of the Pendulum goal, instead of 100,000)."""
    gamma: float = 0.99
    """Discount of the TD target."""
    actor_lr: float = 1e-3
    """Adam step size of the actor."""
    critic_lr: float = 1e-3
    """Adam step size of the critic."""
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
    """Hidden layer widths of the actor and of the critic."""
    steps_per_iteration: int = 1_000
    """Environment steps per row of the history (one gradient step per environment step); keep
    ``eval_every_steps`` a multiple of it, since evaluations happen when a row is logged."""


def critic_targets(rewards, next_obs, terminated, target_actor, target_critic, gamma):
    """The TD(0) targets y = r + gamma (1 - terminated) Q_phi'(s', mu_theta'(s')), without gradient.

    ``terminated`` is 1 where s' is a terminal state; a truncated s' is bootstrapped.
    """
    with torch.no_grad():
        next_q = target_critic(next_obs, target_actor(next_obs))
        return rewards + gamma * (1.0 - terminated) * next_q


def critic_loss(critic, obs, actions, targets):
    """Mean squared TD error, mean (Q_phi(s, a) - y)^2 (the targets are constants)."""
    return (critic(obs, actions) - targets.detach()).pow(2).mean()


def actor_loss(actor, critic, obs):
    """-mean Q_phi(s, mu_theta(s)): its gradient in theta is minus the deterministic policy gradient."""
    return -critic(obs, actor(obs)).mean()


def update_critic(critic, optimizer, batch, target_actor, target_critic, gamma):
    """One Adam step of the critic on a minibatch; returns the loss."""
    targets = critic_targets(batch.rewards, batch.next_obs, batch.terminated, target_actor, target_critic, gamma)
    loss = critic_loss(critic, batch.obs, batch.actions, targets)
    optimizer.zero_grad()
    loss.backward()
    optimizer.step()
    return loss.item()


def update_actor(actor, critic, optimizer, obs):
    """One Adam step of the actor on -mean Q(s, mu(s)); the critic is frozen (gets no gradient)."""
    critic.requires_grad_(False)
    try:
        loss = actor_loss(actor, critic, obs)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    finally:
        critic.requires_grad_(True)
    return loss.item()


def make_networks(env, hidden):
    """The actor mu_theta (tanh-squashed to the action bounds) and the critic Q_phi for ``env``."""
    obs_dim = env.observation_space.shape[0]
    act_dim = env.action_space.shape[0]
    scale = float(env.action_space.high[0])
    return DeterministicMLP(obs_dim, act_dim, hidden, action_scale=scale), QMLP(obs_dim, act_dim, hidden)


@contextlib.contextmanager
def off_policy_run(name, env_id, config, seed):
    """Set up an off-policy run: yields ``(env, history)``, one environment stepped a transition at a
    time and the :class:`~pgcourse.history.History` with its evaluations on fresh episodes.

    Inside, torch is single-threaded and seeded with ``seed`` (both restored on exit, see
    :func:`pgcourse.algos.run.torch_scope`); the environments are closed on exit.
    """
    with contextlib.ExitStack() as stack:
        stack.enter_context(torch_scope(seed))
        env = gym.make(env_id)
        stack.callback(env.close)
        evaluator = None
        if config.eval_every_steps:
            evaluator = stack.enter_context(PolicyEvaluation(env_id, config.eval_episodes, seed))
        history = History(config.total_steps, evaluator, config.eval_every_steps, config.stop_return,
                          desc=f"{name} {env_id}", progress_bar=config.progress)
        stack.callback(history.bar.close)
        yield env, history


def train(env_id, config=Config(), seed=0):
    """Train DDPG; return ``(actor, history)``.

    ``history`` has one row per ``steps_per_iteration`` environment steps: ``iteration``, ``step``,
    ``mean_return`` (of the episodes that finished in the iteration, NaN if none), ``critic_loss``,
    ``actor_loss`` (means over the iteration's updates, NaN during the warm-up), ``q_mean`` (mean
    Q(s, mu(s)) of the last minibatch), ``episodes``, ``wall_time`` (seconds of training,
    evaluations excluded) and ``eval_return`` when an evaluation was due.
    """
    with off_policy_run("ddpg", env_id, config, seed) as (env, history):
        if not isinstance(env.action_space, gym.spaces.Box):
            raise ValueError("DDPG needs a continuous (Box) action space")
        actor, critic = make_networks(env, config.hidden)
        target_actor, target_critic = copy.deepcopy(actor), copy.deepcopy(critic)
        actor_opt = torch.optim.Adam(actor.parameters(), lr=config.actor_lr)
        critic_opt = torch.optim.Adam(critic.parameters(), lr=config.critic_lr)
        obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
        buffer = ReplayBuffer(obs_dim, act_dim, config.buffer_size, seed=seed)
        collector = StepCollector(env, buffer, seed=seed)
        noise = gaussian_noise(config.noise_sigma, env.action_space, np.random.default_rng(seed + 1))

        while not history.done(collector.total_steps):
            finished = len(collector.episode_returns)
            c_losses, a_losses = [], []
            for _ in range(config.steps_per_iteration):
                warm = collector.total_steps < config.warmup_steps
                collector.step(None if warm else actor, noise)
                if collector.total_steps < config.warmup_steps:
                    continue
                batch = buffer.sample(config.batch_size)
                c_losses.append(update_critic(critic, critic_opt, batch, target_actor, target_critic, config.gamma))
                a_losses.append(update_actor(actor, critic, actor_opt, batch.obs))
                polyak_update(target_critic, critic, config.xi)
                polyak_update(target_actor, actor, config.xi)

            new = collector.episode_returns[finished:]
            with torch.no_grad():
                q_mean = critic(batch.obs, actor(batch.obs)).mean().item() if c_losses else np.nan
            history.log({
                "step": collector.total_steps,
                "mean_return": float(np.mean(new)) if new else np.nan,
                "critic_loss": float(np.mean(c_losses)) if c_losses else np.nan,
                "actor_loss": float(np.mean(a_losses)) if a_losses else np.nan,
                "q_mean": q_mean,
                "episodes": len(new),
            }, learner=actor)
        return actor, history.table()
