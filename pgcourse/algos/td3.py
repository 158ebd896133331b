r"""Twin delayed deep deterministic policy gradient (TD3, Fujimoto et al. 2018, Algorithm 1).

DDPG (:mod:`pgcourse.algos.ddpg`) with three changes, each aimed at the overestimation of its
critic (``benchmarks/overestimation.py`` measures what each one does to it):

1. **Clipped double-Q.**  Two critics Q_phi1, Q_phi2, each regressed on the *smaller* of the two
   target critics: y = r + gamma (1 - terminated) min_i Q_phi'_i(s', a~').  The maximisation
   bias of one critic is not shared by an independently initialised second one, and the minimum
   turns an upward error into a downward one.
2. **Target policy smoothing.**  The target action is the target actor's action plus clipped
   noise, a~' = clip(mu_theta'(s') + clip(sigma~ z, -c, c), low, high), z ~ N(0, I): the
   target is an average of Q' over a small neighbourhood of the action, so a narrow peak of the
   critic cannot be exploited by the actor.
3. **Delayed policy updates.**  The actor and the target networks move once every
   ``policy_delay`` (d) critic steps, so the critic's error shrinks before the actor follows it.

Pseudocode::

    initialise the actor mu_theta, the critics Q_phi1, Q_phi2, targets theta' <- theta, phi'_i <- phi_i
    for each environment step t (total_steps of them):
        if t < warmup_steps: a ~ U(action space)  else: a = mu_theta(s) + sigma (high - low) / 2 * N(0, I)
        step the environment with clip(a); store (s, a, r, s', terminated, truncated)
        once warm-up is over, take a minibatch of batch_size transitions and
            a~' = clip(mu_theta'(s') + clip(sigma~ N(0, I), -c, c), low, high)        (no gradient)
            y   = r + gamma (1 - terminated) min(Q_phi'1(s', a~'), Q_phi'2(s', a~'))
            critics: one Adam step on mean (Q_phi1(s, a) - y)^2 + mean (Q_phi2(s, a) - y)^2
            every d-th step:
                actor:   one Adam step on -mean Q_phi1(s, mu_theta(s))              (critics held fixed)
                targets: phi'_i <- (1 - xi) phi'_i + xi phi_i,  theta' <- (1 - xi) theta' + xi theta

Each change can be switched off (``twin_critics=False``, ``target_noise=0``, ``policy_delay=1``);
with all three off the update is DDPG's, which is how the chapter's ablation is run.

Departures from the paper's box and settings, all for a small Pendulum budget: networks of
64-64 instead of 400-300; batches of 128 instead of 100; a random warm-up of 1,000 steps (the
paper's code uses 10,000 on its MuJoCo tasks, its Pendulum-free experiments say nothing smaller).
The noise scales are the paper's, relative to the largest action: exploration 0.1, target
smoothing sigma~ = 0.2 clipped at c = 0.5.  Only ``terminated`` stops the bootstrap (a
time-limit truncation is not the end of the MDP), as in DDPG.
"""

import copy
import dataclasses
import itertools

import numpy as np
import torch

from pgcourse.algos import ddpg
from pgcourse.algos.offpolicy import GaussianBehaviour, OffPolicyConfig, OffPolicyRun, replay_loop
from pgcourse.policies import QMLP, polyak_update

DEFAULT_ENV = "Pendulum-v1"


@dataclasses.dataclass
class Config(OffPolicyConfig):
    """Settings of TD3; the defaults are for Pendulum-v1 (see the module docstring).  Those every
    replay learner has (``total_steps``, ``gamma``, the step sizes, ``batch_size``,
    ``warmup_steps``, ``xi``, ``noise_sigma``, ``hidden``, ...) come from
    :class:`pgcourse.algos.offpolicy.OffPolicyConfig`."""

    twin_critics: bool = True
    """Change 1, clipped double-Q: the target takes the minimum of two target critics (False:
    one critic, DDPG's target)."""
    target_noise: float = 0.2
    """Change 2, target policy smoothing: sigma~, as a fraction of the largest action (0: off)."""
    target_noise_clip: float = 0.5
    """c, the clip of the smoothing noise, as a fraction of the largest action."""
    policy_delay: int = 2
    """Change 3, d: critic steps per actor and target step (1: every step, as DDPG)."""
    probe: object = None
    """Optional diagnostic, ``probe(actor, critic, buffer) -> dict``, called at every row; its
    entries become columns of the history (for measurements such as the critic's overestimation)."""


class TwinQ(torch.nn.Module):
    """Two independently initialised critics Q_phi1(s, a), Q_phi2(s, a); ``forward`` returns both.

    Shared by TD3 and SAC: both fight the overestimation of one critic with the minimum of two.
    """

    def __init__(self, obs_dim, act_dim, hidden=(64, 64)):
        super().__init__()
        self.q1, self.q2 = QMLP(obs_dim, act_dim, hidden), QMLP(obs_dim, act_dim, hidden)

    def forward(self, obs, action):
        return self.q1(obs, action), self.q2(obs, action)


def smoothed_target_action(target_actor, next_obs, z, noise_scale, noise_clip, low, high):
    """a~' = clip(mu_theta'(s') + clip(noise_scale z, -noise_clip, noise_clip), low, high).

    ``z`` is standard normal noise of the actions' shape (the caller draws it, so it is seeded
    and a test can fix it); ``noise_scale``, ``noise_clip`` and the bounds are in action units
    (floats, or tensors with one entry per action dimension).
    """
    noise = torch.clamp(noise_scale * z, -noise_clip, noise_clip)
    return torch.clamp(target_actor(next_obs) + noise, low, high)


def clipped_double_q_targets(rewards, next_obs, next_actions, terminated, target_critic, gamma):
    """y = r + gamma (1 - terminated) min(Q_phi'1(s', a'), Q_phi'2(s', a')), without gradient.

    ``target_critic`` is a :class:`TwinQ` (the minimum of its two heads) or a single critic
    (DDPG's target, for the ablation).
    """
    with torch.no_grad():
        q = target_critic(next_obs, next_actions)
        next_q = torch.min(*q) if isinstance(q, tuple) else q
        return rewards + gamma * (1.0 - terminated) * next_q


def td3_targets(batch, target_actor, target_critic, gamma, z, noise_scale, noise_clip, low, high):
    """TD3's critic targets for a minibatch: :func:`clipped_double_q_targets` at the smoothed target
    action :func:`smoothed_target_action` (the target actor's, never the online actor's)."""
    with torch.no_grad():
        next_actions = smoothed_target_action(target_actor, batch.next_obs, z, noise_scale, noise_clip, low, high)
    return clipped_double_q_targets(batch.rewards, batch.next_obs, next_actions, batch.terminated, target_critic, gamma)


def critic_loss(critic, obs, actions, targets):
    """sum over the critics of mean (Q_phi_i(s, a) - y)^2: both critics regress on the same y."""
    q = critic(obs, actions)
    return sum((qi - targets.detach()).pow(2).mean() for qi in (q if isinstance(q, tuple) else (q,)))


def adam_step(optimizer, loss):
    """Zero the gradients, back-propagate ``loss``, take one step; return the loss as a float."""
    optimizer.zero_grad()
    loss.backward()
    optimizer.step()
    return loss.item()


def first_critic(critic):
    """The critic the actor climbs: Q_phi1 of a :class:`TwinQ` (the paper's choice), else ``critic``."""
    return critic.q1 if isinstance(critic, TwinQ) else critic


def train(env_id, config=Config(), seed=0):
    """Train TD3; return ``(actor, history)``.  The history is DDPG's (see
    :func:`pgcourse.algos.offpolicy.replay_loop`) with ``critic_loss`` (the sum over the two
    critics), ``actor_loss`` and ``q_mean`` = mean Q_phi1(s, mu_theta(s)) of the latest actor step
    (NaN before the first), and the columns of ``config.probe``."""
    with OffPolicyRun("td3", env_id, config, seed) as run:
        actor = run.make_actor(config.hidden)
        critic = TwinQ(run.obs_dim, run.act_dim, config.hidden) if config.twin_critics else run.make_q(config.hidden)
        target_actor, target_critic = copy.deepcopy(actor), copy.deepcopy(critic)
        # fused: Adam's rule in one kernel for all the parameters, faster per step on a CPU
        actor_opt = torch.optim.Adam(actor.parameters(), lr=config.actor_lr, fused=True)
        critic_opt = torch.optim.Adam(critic.parameters(), lr=config.critic_lr, fused=True)
        low, high = (torch.as_tensor(b, dtype=torch.float32) for b in (run.action_low, run.action_high))
        updates, last_actor_loss = itertools.count(1), [np.nan]

        def update(batch):
            z = torch.randn(batch.actions.shape, generator=run.generator)
            y = td3_targets(batch, target_actor, target_critic, config.gamma, z, config.target_noise * run.action_scale,
                            config.target_noise_clip * run.action_scale, low, high)
            c_loss = adam_step(critic_opt, critic_loss(critic, batch.obs, batch.actions, y))
            if next(updates) % config.policy_delay == 0:  # the delayed actor and target updates
                last_actor_loss[0] = ddpg.update_actor(actor, first_critic(critic), actor_opt, batch.obs)
                polyak_update(target_critic, critic, config.xi)
                polyak_update(target_actor, actor, config.xi)
            return {"critic_loss": c_loss, "actor_loss": last_actor_loss[0], "q_mean": -last_actor_loss[0]}

        if config.probe is not None:  # extra columns in every row, measured before the row is logged
            log = run.log
            run.log = lambda row, learner: log({**row, **config.probe(actor, first_critic(critic), run.buffer)}, learner)
        behaviour = GaussianBehaviour(actor, config.noise_sigma * run.action_scale, run.generator)
        return replay_loop(run, behaviour, update, learner=actor)
