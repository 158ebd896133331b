r"""Stochastic value gradients SVG(0), SVG(1) and SVG(inf) (Heess et al. 2015).

All three reparameterise a Gaussian policy, a = pi(s, z; theta) = mu_theta(s) + sigma z with
z ~ N(0, I) and a fixed exploration scale sigma, and follow the pathwise derivative of what comes
after the action.  They differ in how far the derivative goes through the future:

* **SVG(0)** stops at once, in a learned action value:
  grad_theta J ~ mean over replay states and fresh z of grad_theta Q_phi(s, mu_theta(s) + sigma z).
  It is DDPG for a stochastic policy (the critic learns Q of the noisy policy, its target is
  r + gamma (1 - terminated) Q_phi'(s', mu_theta'(s') + sigma z')).
* **SVG(1)** takes one step through a learned model: a dynamics model s' ~ f_omega(s, a) + zeta and a
  reward model r_omega(s, a), both regressions on the replay buffer, and a state value V_phi
  learned by TD(0).  For a real transition (s, a, s') the model's noise is inferred,
  zeta = s' - f_omega(s, a), and the policy climbs
  r_omega(s, a_theta) + gamma V_phi(f_omega(s, a_theta) + zeta),  a_theta = mu_theta(s) + sigma z.
* **SVG(inf)** goes through the whole episode, in a differentiable model of the environment
  (here the exact one, :func:`pgcourse.envs.pointmass.model_step`): the noise of a real episode
  is inferred, z_t = (a_t - mu_theta(s_t)) / sigma and zeta_t = s_{t+1} - f(s_t, a_t), frozen,
  and the episode is replayed in the model from its real s_0 with the current policy, so that
  the return sum_t r(s_t, a_t) is a differentiable function of theta; no critic at all.

Pseudocode of SVG(inf)::

    repeat until total_steps environment steps:
        run pi(., z; theta) for episodes_per_iteration episodes; store them
        for each of the last episodes_per_iteration episodes: infer z_t and zeta_t (constants)
        for updates_per_iteration times:
            s_0 <- the real first state;  for t = 0..T-1:
                a_t = mu_theta(s_t) + sigma z_t;  s_{t+1}, r_t = model(s_t, a_t, zeta_t)
            one Adam step on -mean over episodes of sum_t r_t

For SVG(0) and SVG(1) one iteration is ``steps_per_iteration`` environment steps with one
gradient step each, as in :mod:`pgcourse.algos.ddpg`.  SVG(1)'s value V_phi is learned from the
replay buffer without importance weights, so it is the value of a mixture of recent policies, not
of pi_theta: a bias that Heess et al. correct with importance sampling and that is kept here to
keep the code short (the buffer holds only the recent ``buffer_size`` transitions).

The three are registered as ``svg0``, ``svg1`` and ``svginf``; each has ``Config``, ``train``
and ``DEFAULT_ENV`` like the algorithm modules.
"""

import copy
import dataclasses
from collections.abc import Callable
from types import SimpleNamespace

import torch

from pgcourse.algos import ddpg
from pgcourse.algos.offpolicy import GaussianBehaviour, OffPolicyRun, replay_loop
from pgcourse.algos.run import RunConfig
from pgcourse.policies import QMLP, ValueMLP, mlp, polyak_update


def reparameterized_action(mean_fn, obs, sigma, z):
    """a = mu_theta(s) + sigma z: differentiable in theta through ``mean_fn`` (z is a constant)."""
    return mean_fn(obs) + sigma * z


def infer_policy_noise(mean_fn, obs, actions, sigma):
    """z = (a - mu_theta(s)) / sigma, the noise that made the real action a (no gradient)."""
    with torch.no_grad():
        return (actions - mean_fn(obs)) / sigma


def svg0_actor_loss(mean_fn, critic, obs, sigma, z):
    """-mean Q_phi(s, mu_theta(s) + sigma z): minus SVG(0)'s surrogate."""
    return -critic(obs, reparameterized_action(mean_fn, obs, sigma, z)).mean()


def svg1_actor_loss(mean_fn, model, value, obs, actions, next_obs, sigma, z, gamma):
    """-mean [r_omega(s, a_theta) + gamma V_phi(f_omega(s, a_theta) + zeta)], with the model noise
    zeta = s' - f_omega(s, a) inferred from the real transition (a constant)."""
    with torch.no_grad():
        w = next_obs - model.next_state(obs, actions)
    a = reparameterized_action(mean_fn, obs, sigma, z)
    return -(model.reward(obs, a) + gamma * value(model.next_state(obs, a) + w)).mean()


def rollout_return(mean_fn, model_step, s0, z, w, sigma):
    """SVG(inf)'s objective: the returns of episodes replayed in the model with frozen noise.

    ``s0`` (E, obs_dim) are real start states, ``z`` (T, E, act_dim) and ``w`` (T, E, obs_dim)
    the inferred noises; returns the E returns sum_t r_t, differentiable in theta.
    """
    s, total = s0, 0.0
    for t in range(z.shape[0]):
        a = reparameterized_action(mean_fn, s, sigma, z[t])
        s, r = model_step(s, a, w[t])
        total = total + r
    return total


class Model(torch.nn.Module):
    """SVG(1)'s learned model: f_omega(s, a) = s + mlp(s, a) and r_omega(s, a), one network each."""

    def __init__(self, obs_dim, act_dim, hidden=(64, 64)):
        super().__init__()
        self.delta = mlp([obs_dim + act_dim, *hidden, obs_dim], torch.nn.ReLU)
        self.r = mlp([obs_dim + act_dim, *hidden, 1], torch.nn.ReLU)

    def next_state(self, obs, actions):
        return obs + self.delta(torch.cat([obs, actions], -1))

    def reward(self, obs, actions):
        return self.r(torch.cat([obs, actions], -1)).squeeze(-1)

    def loss(self, batch):
        """Mean squared error of the next state and of the reward on a minibatch."""
        state_error = (self.next_state(batch.obs, batch.actions) - batch.next_obs).pow(2).sum(-1)
        return state_error.mean() + (self.reward(batch.obs, batch.actions) - batch.rewards).pow(2).mean()


@dataclasses.dataclass
class Config(RunConfig):
    """Settings of SVG(0) and SVG(1); the defaults are for Pendulum-v1."""

    total_steps: int = 30_000
    """Environment steps to train for (as DDPG's)."""
    gamma: float = 0.99
    """Discount of the TD targets."""
    actor_lr: float = 1e-3
    """Adam step size of the policy mean."""
    critic_lr: float = 1e-3
    """Adam step size of the critic (and, in SVG(1), of the model)."""
    sigma: float = 0.1
    """Exploration scale of the policy, as a fraction of half the action range."""
    batch_size: int = 128
    """Transitions per minibatch."""
    buffer_size: int = 100_000
    """Capacity of the replay buffer."""
    warmup_steps: int = 1_000
    """Uniformly random actions before learning starts."""
    xi: float = 0.005
    """Polyak rate of the target networks."""
    hidden: tuple = (64, 64)
    """Hidden layer widths of every network."""
    log_every_steps: int = 1_000
    """Environment steps per row of the history."""


def _train_replay(name, env_id, config, seed, one_update):
    """The loop SVG(0) and SVG(1) share: one environment step, then ``one_update(batch)``."""
    with OffPolicyRun(name, env_id, config, seed) as run:
        mean = run.make_actor(config.hidden)
        sigma = config.sigma * run.action_scale
        state = SimpleNamespace(mean=mean, target_mean=copy.deepcopy(mean), sigma=sigma,
                                mean_opt=torch.optim.Adam(mean.parameters(), lr=config.actor_lr),
                                obs_dim=run.obs_dim, act_dim=run.act_dim)
        return replay_loop(run, GaussianBehaviour(mean, sigma, run.generator), one_update(state, config), mean)


def _svg0_update(state, config):
    critic = QMLP(state.obs_dim, state.act_dim, config.hidden)
    target_critic = copy.deepcopy(critic)
    critic_opt = torch.optim.Adam(critic.parameters(), lr=config.critic_lr)

    def noisy_target_policy(obs):  # a' = mu_theta'(s') + sigma z': a sample of the policy at s'
        return state.target_mean(obs) + state.sigma * torch.randn(obs.shape[0], state.act_dim)

    def update(batch):
        c = ddpg.update_critic(critic, critic_opt, batch, noisy_target_policy, target_critic, config.gamma)
        critic.requires_grad_(False)
        loss = svg0_actor_loss(state.mean, critic, batch.obs, state.sigma, torch.randn(len(batch.obs), state.act_dim))
        state.mean_opt.zero_grad()
        loss.backward()
        state.mean_opt.step()
        critic.requires_grad_(True)
        polyak_update(target_critic, critic, config.xi)
        polyak_update(state.target_mean, state.mean, config.xi)
        return {"critic_loss": c, "actor_loss": loss.item()}

    return update


def _svg1_update(state, config):
    model = Model(state.obs_dim, state.act_dim, config.hidden)
    value = ValueMLP(state.obs_dim, config.hidden, activation=torch.nn.ReLU)
    target_value = copy.deepcopy(value)
    opt = torch.optim.Adam([*model.parameters(), *value.parameters()], lr=config.critic_lr)

    def update(batch):
        with torch.no_grad():
            y = batch.rewards + config.gamma * (1.0 - batch.terminated) * target_value(batch.next_obs)
        model_loss = model.loss(batch)
        value_loss = (value(batch.obs) - y).pow(2).mean()
        opt.zero_grad()
        (model_loss + value_loss).backward()
        opt.step()
        model.requires_grad_(False)
        value.requires_grad_(False)
        z = torch.randn(len(batch.obs), state.act_dim)
        loss = svg1_actor_loss(state.mean, model, value, batch.obs, batch.actions, batch.next_obs,
                               state.sigma, z, config.gamma)
        state.mean_opt.zero_grad()
        loss.backward()
        state.mean_opt.step()
        model.requires_grad_(True)
        value.requires_grad_(True)
        polyak_update(target_value, value, config.xi)
        return {"model_loss": model_loss.item(), "value_loss": value_loss.item(), "actor_loss": loss.item()}

    return update


def train_svg0(env_id, config=Config(), seed=0):
    """Train SVG(0); return ``(mean, history)`` (``mean`` is mu_theta, the evaluated policy)."""
    return _train_replay("svg0", env_id, config, seed, _svg0_update)


def train_svg1(env_id, config=Config(), seed=0):
    """Train SVG(1) with a learned model and value; return ``(mean, history)``."""
    return _train_replay("svg1", env_id, config, seed, _svg1_update)


@dataclasses.dataclass
class InfConfig(RunConfig):
    """Settings of SVG(inf); the defaults are for ``pgcourse/PointMass-v0``."""

    total_steps: int = 20_000
    """Environment steps to train for."""
    lr: float = 1e-2
    """Adam step size of the policy mean."""
    sigma: float = 0.1
    """Exploration scale of the policy, as a fraction of half the action range."""
    episodes_per_iteration: int = 4
    """Real episodes per iteration, whose noise is inferred and replayed."""
    updates_per_iteration: int = 20
    """Gradient steps on the same frozen noise (the model re-simulates the episodes each time)."""
    hidden: tuple = (32, 32)
    """Hidden layer widths of the policy mean."""
    model: Callable | None = None
    """Replaces the environment's ``model_step`` (e.g. a wrong model, to measure the bias it causes)."""


def train_svginf(env_id, config=InfConfig(), seed=0):
    """Train SVG(inf) through the environment's torch model; return ``(mean, history)``.

    The environment must expose ``model_step(state, action, noise) -> (next_state, reward)`` on
    its unwrapped instance (``pgcourse/PointMass-v0`` does), unless ``config.model`` replaces it.
    ``history`` has one row per iteration: ``step``, ``mean_return`` (of the real episodes),
    ``model_return`` (the mean replayed return at the last update), ``episodes``, ``wall_time`` and
    ``eval_return`` when an evaluation was due.
    """
    with OffPolicyRun("svginf", env_id, config, seed) as run:
        model_step = config.model or getattr(run.env.unwrapped, "model_step", None)
        if model_step is None:
            raise ValueError(f"{env_id} has no differentiable model_step; SVG(inf) needs one")
        mean = run.make_actor(config.hidden)
        sigma = config.sigma * run.action_scale
        opt = torch.optim.Adam(mean.parameters(), lr=config.lr)
        behaviour = GaussianBehaviour(mean, sigma, run.generator)

        while not run.done():
            episodes = run.collect_episodes(config.episodes_per_iteration, behaviour)
            obs = torch.stack([e.obs for e in episodes], 1)  # (T, E, obs_dim), all of one length
            actions = torch.stack([e.drawn_actions for e in episodes], 1)
            next_obs = torch.stack([e.next_obs for e in episodes], 1)
            z = infer_policy_noise(mean, obs, actions, sigma)
            with torch.no_grad():
                w = next_obs - model_step(obs, actions)[0]
            for _ in range(config.updates_per_iteration):
                model_return = rollout_return(mean, model_step, obs[0], z, w, sigma).mean()
                opt.zero_grad()
                (-model_return).backward()
                opt.step()
            run.log({"model_return": model_return.item()}, mean)
        return mean, run.table()


svg0 = SimpleNamespace(Config=Config, train=train_svg0, DEFAULT_ENV="Pendulum-v1")
svg1 = SimpleNamespace(Config=Config, train=train_svg1, DEFAULT_ENV="Pendulum-v1")
svginf = SimpleNamespace(Config=InfConfig, train=train_svginf, DEFAULT_ENV="pgcourse/PointMass-v0")
