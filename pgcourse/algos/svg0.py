r"""SVG(0) (Heess et al. 2015): the pathwise derivative of a learned action value, for a
stochastic policy.

The policy is a = mu_theta(s) + sigma z, z ~ N(0, I), with sigma a fixed fraction
``noise_sigma`` of half the action range.  The critic Q_phi(s, a) learns the action value of this
noisy policy, and the actor climbs it at a reparameterised action:

    grad_theta J ~ mean over replayed s and fresh z of grad_theta Q_phi(s, mu_theta(s) + sigma z).

Pseudocode (the loop is :func:`pgcourse.algos.offpolicy.replay_loop`'s)::

    initialise mu_theta, Q_phi, targets theta' <- theta, phi' <- phi
    for each environment step:
        a = mu_theta(s) + sigma z (uniform during the warm-up); store (s, a, r, s', ...)
        once warm, on a minibatch of replayed (s, a, r, s'):
            y      = r + gamma (1 - terminated) Q_phi'(s', mu_theta'(s') + sigma z')   (no gradient)
            critic: one Adam step on mean (Q_phi(s, a) - y)^2
            actor:  one Adam step on -mean Q_phi(s, mu_theta(s) + sigma z), z fresh   (phi frozen)
            targets: Polyak averaging with rate xi

With sigma -> 0 it is DDPG (:mod:`pgcourse.algos.ddpg`, whose critic pieces it reuses).  The
critic learns from the action as the policy drew it (the environment's clip is part of the
environment here).  Departures from Heess et al.'s SVG(0) with replay: the actor's noise z is
drawn afresh at each replayed state rather than inferred from the stored action, and the
replayed transitions carry no importance weight, so this is the gradient of E_z Q_phi(s,
mu_theta(s) + sigma z) over the replay's states, as DDPG's is of Q_phi(s, mu_theta(s)); the
target networks are Polyak averages, as in DDPG.
"""

import copy
import dataclasses

import torch

from pgcourse.algos import ddpg
from pgcourse.algos.offpolicy import GaussianBehaviour, OffPolicyConfig, OffPolicyRun, frozen, replay_loop
from pgcourse.algos.svg import svg0_actor_loss
from pgcourse.policies import polyak_update

DEFAULT_ENV = "Pendulum-v1"


@dataclasses.dataclass
class Config(OffPolicyConfig):
    """Settings of SVG(0); the defaults are for Pendulum-v1.  ``noise_sigma`` is the policy's own
    standard deviation sigma, as a fraction of half the action range."""


def train(env_id, config=Config(), seed=0):
    """Train SVG(0); return ``(mean, history)`` (``mean`` is mu_theta, the evaluated policy).

    ``history`` has DDPG's columns with ``critic_loss`` and ``actor_loss``."""
    with OffPolicyRun("svg0", env_id, config, seed) as run:
        mean, critic = run.make_actor(config.hidden), run.make_q(config.hidden)
        target_mean, target_critic = copy.deepcopy(mean), copy.deepcopy(critic)
        mean_opt = torch.optim.Adam(mean.parameters(), lr=config.actor_lr)
        critic_opt = torch.optim.Adam(critic.parameters(), lr=config.critic_lr)
        sigma = config.noise_sigma * run.action_scale

        def noisy_target_policy(obs):  # a' = mu_theta'(s') + sigma z': a sample of the policy at s'
            return target_mean(obs) + sigma * torch.randn(obs.shape[0], run.act_dim)

        def update(batch):
            batch = dataclasses.replace(batch, actions=batch.drawn_actions)  # Q of the policy's own actions
            c_loss = ddpg.update_critic(critic, critic_opt, batch, noisy_target_policy, target_critic, config.gamma)
            with frozen(critic):
                z = torch.randn(len(batch.obs), run.act_dim)
                loss = svg0_actor_loss(mean, critic, batch.obs, sigma, z)
                mean_opt.zero_grad()
                loss.backward()
                mean_opt.step()
            polyak_update(target_critic, critic, config.xi)
            polyak_update(target_mean, mean, config.xi)
            return {"critic_loss": c_loss, "actor_loss": loss.item()}

        return replay_loop(run, GaussianBehaviour(mean, sigma, run.generator), update, learner=mean)
