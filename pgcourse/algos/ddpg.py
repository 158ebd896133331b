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
        step the environment with clip(a); store (s, clip(a), r, s', terminated, truncated)
        once warm-up is over, take a minibatch of batch_size transitions and
            y      = r + gamma (1 - terminated) Q_phi'(s', mu_theta'(s'))       (no gradient)
            critic: one Adam step on mean (Q_phi(s, a) - y)^2
            actor:  one Adam step on -mean Q_phi(s, mu_theta(s))               (phi held fixed)
            targets: phi' <- (1 - xi) phi' + xi phi,  theta' <- (1 - xi) theta' + xi theta

Only ``terminated`` stops the bootstrap: a time-limit truncation (Pendulum-v1 ends every
episode so, after 200 steps) is not the end of the MDP, and Q'(s', .) is still the value of s'.
The loop is :func:`pgcourse.algos.offpolicy.replay_loop`'s; ``train`` defines the minibatch
``update``.  The buffer holds the executed, clipped action, as in Lillicrap et al.'s Algorithm 1, so the critic
learns the value of what the environment did.  The actor is mu_theta(s) = offset + scale *
tanh(mlp(s)) with scale = (high - low) / 2 and offset = (high + low) / 2 per action dimension, so
its actions span the action box.

The defaults are tuned for Pendulum-v1 to learn in few environment steps and few seconds: small
networks (64-64), a short random warm-up (1,000 steps) and the same step size, 1e-3, for the
actor and the critic (Lillicrap et al. use 1e-4 and 1e-3); see ``benchmarks/vs_sb3_offpolicy.py`` for
the comparison with Stable-Baselines3.  Departures from Algorithm 1: Gaussian exploration noise in
place of an Ornstein-Uhlenbeck process, a uniform random warm-up, no batch normalisation and no
weight decay of the critic.
"""

import copy
import dataclasses

import torch

from pgcourse.algos.offpolicy import GaussianBehaviour, OffPolicyConfig, OffPolicyRun, frozen, replay_loop
from pgcourse.policies import polyak_update

DEFAULT_ENV = "Pendulum-v1"


@dataclasses.dataclass
class Config(OffPolicyConfig):
    """Settings of DDPG; the defaults are for Pendulum-v1 (see the module docstring).  Every
    setting is :class:`pgcourse.algos.offpolicy.OffPolicyConfig`'s; ``noise_sigma`` is the
    standard deviation of the exploration noise as a fraction of half the action range."""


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
    with frozen(critic):
        loss = actor_loss(actor, critic, obs)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    return loss.item()


def train(env_id, config=Config(), seed=0):
    """Train DDPG; return ``(actor, history)``.

    ``history`` has one row per ``log_every_steps`` environment steps: ``iteration``, ``step``,
    ``mean_return`` (of the episodes that finished in the iteration, NaN if none), ``episodes``,
    ``critic_loss``, ``actor_loss`` and ``q_mean`` (mean Q(s, mu(s)) on the minibatch) as means over
    the iteration's updates (absent during the warm-up), ``wall_time`` (seconds of training,
    evaluations excluded) and ``eval_return`` when an evaluation was due.
    """
    with OffPolicyRun("ddpg", env_id, config, seed) as run:
        actor, critic = run.make_actor(config.hidden), run.make_q(config.hidden)
        target_actor, target_critic = copy.deepcopy(actor), copy.deepcopy(critic)
        actor_opt = torch.optim.Adam(actor.parameters(), lr=config.actor_lr)
        critic_opt = torch.optim.Adam(critic.parameters(), lr=config.critic_lr)

        def update(batch):
            c_loss = update_critic(critic, critic_opt, batch, target_actor, target_critic, config.gamma)
            a_loss = update_actor(actor, critic, actor_opt, batch.obs)
            polyak_update(target_critic, critic, config.xi)
            polyak_update(target_actor, actor, config.xi)
            return {"critic_loss": c_loss, "actor_loss": a_loss, "q_mean": -a_loss}

        behaviour = GaussianBehaviour(actor, config.noise_sigma * run.action_scale, run.generator)
        return replay_loop(run, behaviour, update, learner=actor)
