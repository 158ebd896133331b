r"""Soft actor-critic (SAC, Haarnoja et al. 2018), with the automatic temperature of Haarnoja et al.,
"Soft Actor-Critic Algorithms and Applications" (2018, Algorithm 1).

In the language of Chapter 9, SAC is SVG(0) with an entropy bonus and a squashed Gaussian.  The
policy is a reparameterised Gaussian pushed through tanh,

    u = m_theta(s) + sigma_theta(s) * z,  z ~ N(0, I),     a = c tanh(u)   (c: the largest action),

and it maximises the soft value E[Q(s, a) - nu log pi_theta(a | s)] by the pathwise derivative
through a, exactly as SVG(0) climbs Q(s, mu_theta(s) + sigma z).  Because a is a change of
variables of u, its density carries the Jacobian (the log-determinant correction of Haarnoja et
al.'s Appendix C):

    log pi_theta(a | s) = log N(u; m, sigma^2) - sum_j log(c (1 - tanh(u_j)^2)).

The temperature nu (alpha in the papers; alpha is a step size in this book) is learned so that
the policy's entropy stays near a target H_bar (-dim(A), the paper's choice): J(nu) = E[-nu (log pi(a | s) + H_bar)].

Pseudocode::

    initialise pi_theta, the critics Q_phi1, Q_phi2, targets phi'_i <- phi_i, log nu <- log initial_temperature
    for each environment step t (total_steps of them):
        if t < warmup_steps: a ~ U(action space)  else: a ~ pi_theta(. | s)
        step the environment with a; store (s, a, r, s', terminated, truncated)
        once warm-up is over, take a minibatch of batch_size transitions and
            a' ~ pi_theta(. | s')                                            (fresh, no gradient)
            y  = r + gamma (1 - terminated) (min_i Q_phi'_i(s', a') - nu log pi_theta(a' | s'))
            critics: one Adam step on sum_i mean (Q_phi_i(s, a) - y)^2
            actor:   a~ = c tanh(m_theta(s) + sigma_theta(s) z), one Adam step on
                     mean(nu log pi_theta(a~ | s) - min_i Q_phi_i(s, a~))    (critics held fixed)
            nu:      one Adam step on log nu for mean(-nu (log pi_theta(a~ | s) + H_bar))
            targets: phi'_i <- (1 - xi) phi'_i + xi phi_i

The evaluated (deterministic) policy is a = c tanh(m_theta(s)).  Departures, for a small
Pendulum budget: networks of 64-64 instead of 256-256, batches of 128 instead of 256, a random
warm-up of 1,000 steps; log sigma is clipped to [-20, 2] (as the authors' code does) so that
the density stays finite.
"""

import copy
import dataclasses
import math

import torch
import torch.nn.functional as F

from pgcourse.algos.offpolicy import OffPolicyConfig, OffPolicyRun, frozen, replay_loop
from pgcourse.algos.td3 import TwinQ, adam_step, critic_loss
from pgcourse.policies import _as_tensor, mlp, polyak_update

DEFAULT_ENV = "Pendulum-v1"
LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0


@dataclasses.dataclass
class Config(OffPolicyConfig):
    """Settings of SAC; the defaults are for Pendulum-v1 (see the module docstring).  Those every
    replay learner has come from :class:`pgcourse.algos.offpolicy.OffPolicyConfig`
    (``noise_sigma`` is unused: SAC explores by sampling its own policy)."""

    temperature_lr: float = 1e-3
    """Adam step size of log nu, the log of the temperature."""
    initial_temperature: float = 1.0
    """The temperature before it is learned."""
    target_entropy: float | None = None
    """H_bar, the entropy the temperature aims at (None: -dim(A))."""


def log1m_tanh_squared(u):
    """log(1 - tanh(u)^2), computed stably as 2 (log 2 - u - softplus(-2u)).

    (1 - tanh^2 u = 4 / (e^u + e^-u)^2; for |u| beyond about 9, 1 - tanh(u)^2 rounds to 0 in
    float32 and its log to -inf, while this form stays exact.)
    """
    return 2.0 * (math.log(2.0) - u - F.softplus(-2.0 * u))


def squashed_log_prob(u, mean, log_std, action_scale=1.0):
    """log pi(a | s) of a = action_scale * tanh(u), u ~ N(mean, exp(log_std)^2), summed over the
    action's components:

        log pi(a) = log N(u; mean, std^2) - sum_j [log action_scale + log(1 - tanh(u_j)^2)],

    the change of variables a = c tanh(u), whose Jacobian is diagonal with entries c (1 - tanh^2 u_j).
    """
    # log N(u; mean, std^2), written out: a Normal object per call costs more than the arithmetic
    gaussian = (-0.5 * ((u - mean) / log_std.exp()).pow(2) - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)
    log_scale = torch.log(torch.as_tensor(action_scale, dtype=u.dtype))
    return gaussian - (log_scale + log1m_tanh_squared(u)).sum(-1)


class SquashedGaussianMLP(torch.nn.Module):
    """pi_theta(a | s): a = c tanh(u), u ~ N(m_theta(s), sigma_theta(s)^2), one MLP trunk with a
    mean head and a log-std head.  ``forward`` is the deterministic action c tanh(m_theta(s)) (what
    is evaluated); ``sample`` draws a reparameterised action and its log-probability."""

    def __init__(self, obs_dim, act_dim, hidden=(64, 64), action_scale=1.0, action_offset=0.0):
        super().__init__()
        self.trunk = mlp([obs_dim, *hidden], torch.nn.ReLU, output_activation=torch.nn.ReLU)
        self.mean = torch.nn.Linear(hidden[-1], act_dim)
        self.log_std = torch.nn.Linear(hidden[-1], act_dim)
        # buffers, not parameters (as in DeterministicMLP): a = offset + scale tanh(u) spans [low, high]
        self.register_buffer("action_scale", torch.as_tensor(action_scale, dtype=torch.float32))
        self.register_buffer("action_offset", torch.as_tensor(action_offset, dtype=torch.float32))

    def params(self, obs):
        """m_theta(s) and log sigma_theta(s) (clipped to [LOG_STD_MIN, LOG_STD_MAX])."""
        h = self.trunk(_as_tensor(obs))
        return self.mean(h), self.log_std(h).clamp(LOG_STD_MIN, LOG_STD_MAX)

    def forward(self, obs):
        return self.action_offset + self.action_scale * torch.tanh(self.params(obs)[0])

    mode = forward

    def sample(self, obs, z=None, generator=None):
        """``(a, log pi(a | s))`` with a = offset + c tanh(m + sigma z); ``z`` ~ N(0, I) is drawn from
        ``generator`` (torch's global one if None) unless given.  Differentiable in theta (the
        reparameterisation trick)."""
        mean, log_std = self.params(obs)
        if z is None:
            z = torch.randn(mean.shape, generator=generator)
        u = mean + log_std.exp() * z
        a = self.action_offset + self.action_scale * torch.tanh(u)
        return a, squashed_log_prob(u, mean, log_std, self.action_scale)


def soft_targets(batch, actor, target_critic, nu, gamma):
    """y = r + gamma (1 - terminated) (min_i Q_phi'_i(s', a') - nu log pi(a' | s')), a' ~ pi(. | s')
    drawn fresh from the *current* policy (SAC has no target actor); no gradient."""
    with torch.no_grad():
        next_actions, next_log_prob = actor.sample(batch.next_obs)
        next_q = torch.min(*target_critic(batch.next_obs, next_actions))
        return batch.rewards + gamma * (1.0 - batch.terminated) * (next_q - nu * next_log_prob)


def actor_loss(actor, critic, obs, nu):
    """``(loss, log_prob)``: loss = mean(nu log pi(a~ | s) - min_i Q_phi_i(s, a~)) at a
    reparameterised a~ (SVG(0)'s objective with the entropy bonus); log_prob is detached, for
    the temperature step."""
    actions, log_prob = actor.sample(obs)
    q = torch.min(*critic(obs, actions))
    return (nu * log_prob - q).mean(), log_prob.detach()


def temperature_loss(log_temperature, log_prob, target_entropy):
    """J(nu) = mean(-nu (log pi(a | s) + H_bar)) with nu = exp(log_temperature): nu grows
    when the entropy -log pi is below the target H_bar and shrinks when it is above."""
    return -(log_temperature.exp() * (log_prob.detach() + target_entropy)).mean()


def update_actor(actor, critic, optimizer, obs, nu):
    """One Adam step of the actor (the critics get no gradient); returns ``(loss, log_prob)``."""
    with frozen(critic):
        loss, log_prob = actor_loss(actor, critic, obs, nu)
        return adam_step(optimizer, loss), log_prob


def train(env_id, config=Config(), seed=0):
    """Train SAC; return ``(actor, history)``.  The history is DDPG's (see
    :func:`pgcourse.algos.offpolicy.replay_loop`) with ``critic_loss``, ``actor_loss``,
    ``temperature`` (nu) and ``entropy`` (-log pi on the minibatch) as means over the row."""
    with OffPolicyRun("sac", env_id, config, seed) as run:
        actor = SquashedGaussianMLP(run.obs_dim, run.act_dim, config.hidden, run.action_scale, run.action_offset)
        critic = TwinQ(run.obs_dim, run.act_dim, config.hidden)
        target_critic = copy.deepcopy(critic)
        log_temperature = torch.tensor(math.log(config.initial_temperature), requires_grad=True)
        target_entropy = -run.act_dim if config.target_entropy is None else config.target_entropy
        # fused: Adam's rule in one kernel for all the parameters, faster per step on a CPU
        actor_opt = torch.optim.Adam(actor.parameters(), lr=config.actor_lr, fused=True)
        critic_opt = torch.optim.Adam(critic.parameters(), lr=config.critic_lr, fused=True)
        temperature_opt = torch.optim.Adam([log_temperature], lr=config.temperature_lr, fused=True)

        def update(batch):
            nu = log_temperature.exp().item()
            y = soft_targets(batch, actor, target_critic, nu, config.gamma)
            c_loss = adam_step(critic_opt, critic_loss(critic, batch.obs, batch.actions, y))
            a_loss, log_prob = update_actor(actor, critic, actor_opt, batch.obs, nu)
            adam_step(temperature_opt, temperature_loss(log_temperature, log_prob, target_entropy))
            polyak_update(target_critic, critic, config.xi)
            return {"critic_loss": c_loss, "actor_loss": a_loss, "temperature": nu, "entropy": -log_prob.mean().item()}

        def behaviour(obs):  # a ~ pi_theta(. | s), with the run's exploration generator
            return actor.sample(obs, generator=run.generator)

        return replay_loop(run, behaviour, update, learner=actor)
