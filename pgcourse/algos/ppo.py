r"""Proximal policy optimisation (PPO), with the clipped surrogate or the adaptive KL penalty.

Schulman et al. (2017).  Both versions keep the new policy near the one that collected the data
while taking several epochs of minibatch steps on one batch, which vanilla policy gradient
cannot: after its first step the batch is off-policy, and the importance-sampled surrogate
L(theta) = mean_t w_t(theta) A_hat_t with w_t(theta) = pi_theta(a_t|s_t) / pi_old(a_t|s_t) is
only trusted near theta_old (Chapter 8).

Pseudocode (one iteration is one batch)::

    initialise the actor pi_theta, the critic V_phi; beta <- beta_init
    while fewer than total_steps environment steps have been taken:
        run pi_old = pi_theta for T steps in each of N environments -> (T, N) arrays,
            with log pi_old(a_t|s_t) and V_phi(s_t), V_phi(s_{t+1})
        A_hat_t = GAE(gamma, lam);  R_hat_t = A_hat_t + V_phi(s_t)     (fixed for the iteration)
        for epoch = 1 .. epochs:
            for each minibatch M of the T*N steps (shuffled):
                A <- A_hat standardised over M (optional)
                w_t = exp(log pi_theta(a_t|s_t) - log pi_old(a_t|s_t))
                objective = "clip": L_t = min(w_t A_t, clip(w_t, 1 - eps, 1 + eps) A_t)
                            "kl":   L_t = w_t A_t - beta KL(pi_old(.|s_t) || pi_theta(.|s_t))
                loss = -mean_M L_t + c_v mean_M (V_phi(s_t) - R_hat_t)^2
                one Adam step on loss (gradient norm of each network clipped)
        "kl" only, with d = mean KL(pi_old || pi_theta) over the batch after the epochs:
            if d > 1.5 d_targ: beta <- 2 beta       (the step went too far: penalise more)
            if d < d_targ / 1.5: beta <- beta / 2   (too timid: penalise less)

Discrete actions use a categorical policy, continuous ones a Gaussian with a learned log-std;
the Gaussian's samples are clipped to the action space only when they are sent to the
environment (:mod:`pgcourse.rollout`), and log pi is always of the unclipped sample.
"""

import dataclasses

import numpy as np
import torch
from torch.distributions import Categorical, Independent, Normal, kl_divergence

from pgcourse import returns
from pgcourse.algos.onpolicy import approx_kl, explained_variance, flat_batch, minibatches
from pgcourse.algos.run import Run, RunConfig, adam
from pgcourse.trust_region import detached

DEFAULT_ENV = "CartPole-v1"


@dataclasses.dataclass
class Config(RunConfig):
    """Settings of PPO; the defaults are for CartPole-v1 (``default_config`` has Pendulum-v1's).

    Tuned on seeds 100-109 of CartPole-v1 (time to a 475 evaluation, ``benchmarks/vs_sb3.py``):
    4 epochs of two minibatches (half the batch each) with a large step size took about a fifth
    of the seconds of 10 epochs of 64-step minibatches with lr 1e-3, at a similar number of
    environment steps (medians 0.97 s and 5.3 s on an overloaded 2-core machine).

    The settings every algorithm has (``total_steps``, ``eval_every_steps``, ``eval_episodes``,
    ``stop_return``, ``progress``) are those of :class:`pgcourse.algos.run.RunConfig`.
    """

    objective: str = "clip"
    """"clip": the clipped surrogate; "kl": the surrogate with the adaptive KL penalty."""
    num_envs: int = 8
    """N, parallel copies of the environment."""
    n_steps: int = 32
    """T, steps per environment in each batch."""
    epochs: int = 4
    """Passes over each batch."""
    minibatch_size: int = 128
    """Steps per minibatch."""
    gamma: float = 0.99
    """Discount."""
    lam: float = 0.95
    """lambda of GAE."""
    lr: float = 2e-3
    """Adam step size of the actor."""
    value_lr: float | None = None
    """Adam step size of the critic (None: the same as ``lr``)."""
    clip: float = 0.2
    """epsilon, the clip radius of the ratio ("clip")."""
    beta_init: float = 1.0
    """Initial KL coefficient beta ("kl")."""
    kl_target: float = 0.01
    """d_targ, the target mean KL per iteration ("kl")."""
    value_coef: float = 0.5
    """c_v, weight of the critic's squared error."""
    normalize_advantages: bool = True
    """Standardise A_hat within each minibatch."""
    max_grad_norm: float | None = 0.5
    """Clip each network's gradient to this norm (None: no clipping)."""
    hidden: tuple = (64, 64)
    """Hidden layer widths of the actor and of the critic."""
    log_std_init: float = 0.0
    """Initial log sigma of a Gaussian policy (continuous actions only)."""


DEFAULTS = {
    # Pendulum: long segments, a short horizon (gamma = 0.9; the reward is dense), more steps.
    "Pendulum-v1": dict(total_steps=150_000, num_envs=4, n_steps=512, epochs=10, minibatch_size=64,
                        gamma=0.9, lam=0.95, lr=1e-3, max_grad_norm=0.5),
}


def default_config(env_id):
    """The defaults of ``Config`` with the environment's own settings from ``DEFAULTS``."""
    return Config(**DEFAULTS.get(env_id, {}))


def clipped_surrogate_loss(log_probs, old_log_probs, advantages, clip=0.2):
    r"""-mean_t min(w_t A_t, clip(w_t, 1 - eps, 1 + eps) A_t), w_t = exp(log pi - log pi_old).

    The minimum makes the objective a pessimistic bound: the clipped term removes the incentive to
    move w_t beyond 1 + eps when A_t > 0 (or below 1 - eps when A_t < 0), while a change that
    makes the objective worse is never clipped away.  ``old_log_probs`` and ``advantages`` are
    constants.

    Book: Chapter 8, section tr-ppo (the clipped objective and its gradient).
    """
    w = torch.exp(log_probs - old_log_probs.detach())
    advantages = advantages.detach()
    return -torch.min(w * advantages, w.clamp(1 - clip, 1 + clip) * advantages).mean()


def kl_penalty_loss(log_probs, old_log_probs, advantages, kl, beta):
    r"""-(mean_t w_t A_t - beta * kl): the importance-sampled surrogate minus the KL penalty.

    ``kl`` is the mean KL(pi_old || pi_theta) over the same states (a differentiable tensor).

    Book: Chapter 8, section tr-ppo (the KL-penalty version).
    """
    w = torch.exp(log_probs - old_log_probs.detach())
    return -((w * advantages.detach()).mean() - beta * kl)


def update_beta(beta, kl, kl_target):
    """The adaptive KL coefficient: double beta if kl > 1.5 d_targ, halve it if kl < d_targ / 1.5.

    Book: Chapter 8, section tr-ppo (the adaptive beta).
    """
    if kl > 1.5 * kl_target:
        return beta * 2.0
    if kl < kl_target / 1.5:
        return beta / 2.0
    return beta


def clip_fraction(log_probs, old_log_probs, clip):
    """The fraction of steps whose ratio w_t lies outside [1 - eps, 1 + eps]."""
    w = torch.exp(log_probs - old_log_probs)
    return ((w - 1).abs() > clip).float().mean()


def ppo_update(policy, critic, optimizer, t, advantages, value_targets, config, beta, generator):
    """The epochs of minibatch steps on one batch ``t`` (a torch Batch flattened to (T*N, ...)).

    Returns a dict of diagnostics: ``kl`` (exact mean KL(pi_old || pi_theta) over the batch after
    the update), ``approx_kl``, ``clip_fraction``, ``policy_loss``, ``value_loss``, ``entropy``.
    """
    with torch.no_grad():
        old_dist = detached(policy(t.obs))
    n = len(t.rewards)
    for _ in range(config.epochs):
        for idx in minibatches(n, config.minibatch_size, generator):
            dist = policy(t.obs[idx])
            log_probs = dist.log_prob(t.actions[idx])
            adv = advantages[idx]
            if config.normalize_advantages and len(idx) > 1:
                adv = (adv - adv.mean()) / (adv.std() + 1e-8)
            if config.objective == "clip":
                policy_loss = clipped_surrogate_loss(log_probs, t.log_probs[idx], adv, config.clip)
            else:
                kl = kl_divergence(_index(old_dist, idx), dist).mean()
                policy_loss = kl_penalty_loss(log_probs, t.log_probs[idx], adv, kl, beta)
            value_loss = (critic(t.obs[idx]) - value_targets[idx]).pow(2).mean()
            optimizer.zero_grad()
            (policy_loss + config.value_coef * value_loss).backward()
            if config.max_grad_norm is not None:
                torch.nn.utils.clip_grad_norm_(policy.parameters(), config.max_grad_norm)
                torch.nn.utils.clip_grad_norm_(critic.parameters(), config.max_grad_norm)
            optimizer.step()
    with torch.no_grad():
        dist = policy(t.obs)
        log_probs = dist.log_prob(t.actions)
        return {
            "kl": kl_divergence(old_dist, dist).mean().item(),
            "approx_kl": approx_kl(t.log_probs, log_probs).item(),
            "clip_fraction": clip_fraction(log_probs, t.log_probs, config.clip).item(),
            "policy_loss": policy_loss.item(),
            "value_loss": value_loss.item(),
            "entropy": dist.entropy().mean().item(),
        }


def _index(dist, idx):
    """The distribution of the steps ``idx`` of a batched categorical or (diagonal) Gaussian one."""
    if isinstance(dist, Independent):
        return Independent(_index(dist.base_dist, idx), dist.reinterpreted_batch_ndims)
    if isinstance(dist, Normal):
        return Normal(dist.loc[idx], dist.scale[idx])
    if isinstance(dist, Categorical):
        return Categorical(logits=dist.logits[idx])
    raise TypeError(f"cannot index {type(dist).__name__}")


def train(env_id, config=None, seed=0):
    """Train an actor and a critic with PPO; return ``(policy, history)``.

    ``config=None`` takes :func:`default_config` of ``env_id``.  ``history`` has one row per
    iteration: ``iteration``, ``step``, ``mean_return`` (episodes that finished in the iteration,
    NaN if none), ``kl``, ``approx_kl``, ``clip_fraction``, ``beta`` (the coefficient used in the
    iteration; NaN for "clip"), ``policy_loss``, ``value_loss``, ``entropy``,
    ``explained_variance``, ``episodes``, ``wall_time`` (seconds of training, evaluations
    excluded), and ``eval_return`` where an evaluation was made.
    """
    config = config or default_config(env_id)
    if config.objective not in ("clip", "kl"):
        raise ValueError(f"objective must be 'clip' or 'kl', not {config.objective!r}")
    with Run("ppo", env_id, config, seed, num_envs=config.num_envs) as run:
        continuous = hasattr(run.envs.single_action_space, "low")
        policy = run.make_policy(config.hidden, **({"log_std_init": config.log_std_init} if continuous else {}))
        critic = run.make_critic(config.hidden)
        optimizer = adam((policy, config.lr), (critic, config.value_lr or config.lr))
        generator = torch.Generator().manual_seed(seed)  # the minibatch order
        beta = config.beta_init
        while not run.done():
            batch = run.collector.segment(policy, config.n_steps, value_fn=critic)
            advantages = returns.gae(batch.rewards, batch.values, batch.next_values, config.gamma,
                                     config.lam, episode_ends=batch.episode_ends)
            value_targets = advantages + batch.values
            t = flat_batch(batch.to_torch())
            adv_t = torch.as_tensor(advantages.reshape(-1), dtype=torch.float32)
            targets_t = torch.as_tensor(value_targets.reshape(-1), dtype=torch.float32)
            stats = ppo_update(policy, critic, optimizer, t, adv_t, targets_t, config, beta, generator)
            row_beta = beta if config.objective == "kl" else np.nan
            if config.objective == "kl":
                beta = update_beta(beta, stats["kl"], config.kl_target)
            run.log({
                "mean_return": float(np.mean(batch.episode_returns)) if batch.episode_returns else np.nan,
                **stats,
                "beta": row_beta,
                "explained_variance": explained_variance(batch.values, value_targets),
                "episodes": len(batch.episode_returns),
            }, policy)
        return policy, run.table()
