r"""Advantage actor-critic, synchronous (A2C), with n-step or GAE advantages.

The synchronous form of the asynchronous advantage actor-critic of Mnih et al. (2016): instead
of many actor threads each applying its own gradients, N copies of the environment step in
lockstep and their experience makes one batch for one gradient step.

Book: Chapter 5, section ac-a2c (the algorithm and its run on CartPole); Chapter 6 sweeps its
lambda (section gae-sweep).

Pseudocode (one iteration is one gradient step)::

    initialise the actor pi_theta and the critic V_phi (two separate networks)
    while fewer than total_steps environment steps have been taken:
        run pi_theta for T steps in each of N environments (episodes continue across iterations)
            -> s_t, a_t, r_t, s_{t+1}, terminated_t, truncated_t         arrays of shape (T, N)
        next values   v'_t = 0 if s_{t+1} is terminal, else V_phi(s_{t+1})
                      (after a time-limit truncation s_{t+1} is the final observation: bootstrap)
        TD residuals  delta_t = r_t + gamma v'_t - V_phi(s_t)
        advantages    A_hat_t = sum_{l >= 0} (gamma lam)^l delta_{t+l}
                      (the sum stops at an episode end and at the end of the segment, where it
                      bootstraps from v' of the last step; lam = 1 is the n-step advantage of
                      A3C, R_hat_t - V_phi(s_t), with the longest look-ahead the segment allows)
        value targets R_hat_t = A_hat_t + V_phi(s_t)
        (optionally, A_hat <- (A_hat - mean) / std over the batch, in the policy term only)
        loss  L(theta, phi) = mean over the T*N steps of
                  - log pi_theta(a_t | s_t) A_hat_t                   policy-gradient term
                  + c_v (V_phi(s_t) - R_hat_t)^2                      critic regression
                  - c_ent H(pi_theta(. | s_t))                        entropy bonus
              (A_hat_t and R_hat_t are constants: no gradient flows through them)
        one Adam step on L (step sizes lr for theta, value_lr for phi),
              each network's gradient norm clipped to max_grad_norm

Actor and critic are separate networks (``make_policy`` and ``ValueMLP``).  A shared trunk saves
computation when the input is an image (Mnih et al. share a convolutional encoder), but for the
small state vectors of this course it saves nothing, while sharing couples the two losses: the
critic's squared error (returns of CartPole reach 100 with gamma = 0.99) would dominate the
policy's gradient unless c_v were tuned against it.  With separate networks, c_v scales only the
critic's gradient, and Adam's steps hardly depend on that scale: the knob that matters is the
critic's own step size ``value_lr``.  c_v is kept so that the loss reads as in the paper.

Discrete actions use a categorical policy, continuous ones a diagonal Gaussian with a learned
log-std (:func:`pgcourse.policies.make_policy`); environments are vectorised with
:func:`pgcourse.rollout.make_vec_env` and advantages come from :func:`pgcourse.returns.gae`.
"""

import dataclasses
from collections.abc import Callable

import torch

from pgcourse import returns
from pgcourse.algos.onpolicy import advantages_and_targets, explained_variance
from pgcourse.algos.run import Run, RunConfig, adam

DEFAULT_ENV = "CartPole-v1"


@dataclasses.dataclass
class Config(RunConfig):
    """Settings of A2C; with the defaults, CartPole-v1 first reaches an evaluation return of 475
    after about 12k steps (median of seeds 0-9, ``benchmarks/cartpole_solve.py a2c``).

    The settings every algorithm has (``total_steps``, ``eval_every_steps``, ``eval_episodes``,
    ``stop_return``, ``progress``) are those of :class:`pgcourse.algos.run.RunConfig`.
    """

    num_envs: int = 8
    """N, parallel copies of the environment."""
    n_steps: int = 16
    """T, steps per environment in each batch (the "n" of n-step returns when lam = 1)."""
    gamma: float = 0.99
    """Discount."""
    lam: float = 0.95
    """lambda of GAE: 0 is the one-step TD residual, 1 the n-step return minus V."""
    lr: float = 1e-3
    """Adam step size of the actor."""
    value_lr: float | None = 1e-2
    """Adam step size of the critic (None: the same as ``lr``)."""
    value_coef: float = 0.5
    """c_v, weight of the critic's squared error."""
    entropy_coef: float = 0.0
    """c_ent, weight of the entropy bonus."""
    normalize_advantages: bool = False
    """Standardise A_hat over each batch in the policy term (the critic targets stay unscaled)."""
    max_grad_norm: float | None = 0.5
    """Clip each network's gradient to this norm (None: no clipping)."""
    hidden: tuple = (64, 64)
    """Hidden layer widths of the actor and of the critic."""
    advantage_fn: Callable | None = None
    """Replaces :func:`pgcourse.returns.gae`, called with the same arguments (the exercises use it)."""


def a2c_loss(log_probs, advantages, values, value_targets, entropy, value_coef=0.5, entropy_coef=0.0):
    r"""The A2C loss, averaged over the batch; its gradient steps both networks at once.

    $L = \overline{-\log\pi_\theta(a_t|s_t)\hat A_t} + c_v\,\overline{(V_\phi(s_t) - \hat R_t)^2}
    - c_{ent}\,\overline{H(\pi_\theta(\cdot|s_t))}$.
    ``advantages`` and ``value_targets`` are treated as constants (detached here).
    """
    policy_loss = -(log_probs * advantages.detach()).mean()
    value_loss = (values - value_targets.detach()).pow(2).mean()
    return policy_loss + value_coef * value_loss - entropy_coef * entropy.mean()


def train(env_id, config=Config(), seed=0):
    """Train an actor and a critic with A2C; return ``(policy, history)``.

    ``history`` has one row per iteration: ``iteration``, ``step`` (environment steps so far),
    ``mean_return`` (of the episodes that finished in the iteration, NaN if none did),
    ``policy_loss``, ``value_loss``, ``entropy``, ``explained_variance``, ``grad_norm`` (of the
    actor, before clipping), ``episodes``, ``wall_time`` (seconds of training, evaluations
    excluded), and ``eval_return`` where an evaluation was made.
    """
    with Run("a2c", env_id, config, seed, num_envs=config.num_envs) as run:
        policy = run.make_policy(config.hidden)
        critic = run.make_critic(config.hidden)
        value_lr = config.lr if config.value_lr is None else config.value_lr
        optimizer = adam((policy, config.lr), (critic, value_lr))
        while not run.done():
            # Collect T steps of each env; estimate A_hat_t and R_hat_t with the current critic.
            batch = run.collector.segment(policy, config.n_steps, value_fn=critic)
            advantages, value_targets = advantages_and_targets(batch, config.gamma, config.lam,
                                                               config.advantage_fn)
            policy_advantages = returns.normalize(advantages) if config.normalize_advantages else advantages

            # Update both networks with one step on the A2C loss.
            data = batch.to_torch()
            dist = policy(data.obs)
            log_probs, entropy = dist.log_prob(data.actions), dist.entropy()
            values = critic(data.obs)
            adv_t = torch.as_tensor(policy_advantages, dtype=torch.float32)
            targets_t = torch.as_tensor(value_targets, dtype=torch.float32)
            loss = a2c_loss(log_probs, adv_t, values, targets_t, entropy, config.value_coef, config.entropy_coef)
            optimizer.zero_grad()
            loss.backward()
            grad_norm = _clip(policy, config.max_grad_norm)
            _clip(critic, config.max_grad_norm)
            optimizer.step()

            with torch.no_grad():
                run.log({"policy_loss": -(log_probs * adv_t).mean().item(),
                         "value_loss": (values - targets_t).pow(2).mean().item(),
                         "entropy": entropy.mean().item(),
                         "explained_variance": explained_variance(batch.values, value_targets),
                         "grad_norm": grad_norm}, policy, batch)
        return policy, run.table()


def _clip(module, max_norm):
    """Clip the gradient norm of ``module``'s parameters; return the norm before clipping."""
    params = [p for p in module.parameters() if p.grad is not None]
    if max_norm is None:
        return torch.nn.utils.get_total_norm([p.grad for p in params]).item()
    return torch.nn.utils.clip_grad_norm_(params, max_norm).item()
