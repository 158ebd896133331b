r"""Proximal policy optimisation (PPO), with the clipped surrogate or the adaptive KL penalty.

Schulman et al. (2017), sections 3-5 and Algorithm 1.  Book: Chapter 8, section tr-ppo (the
objectives), "What our PPO chooses" (the list below) and tr-runs (the learning curves).  Both
versions keep the new policy near the one that collected the data while taking several epochs of
minibatch steps on one batch, which vanilla policy gradient cannot: after its first step the
batch is off-policy, and the importance-sampled surrogate L(theta) = mean_t w_t(theta) A_hat_t
with w_t(theta) = pi_theta(a_t|s_t) / pi_old(a_t|s_t) is only trusted near theta_old.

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
                loss = -mean_M L_t + c_v mean_M (V_phi(s_t) - R_hat_t)^2 - c_2 mean_M H[pi_theta(.|s_t)]
                (target_kl set and approx KL on M > 1.5 target_kl: end the iteration's epochs)
                one Adam step on loss (gradient norm of each network clipped)
        "kl" only, with d = mean KL(pi_old || pi_theta) over the batch after the epochs:
            if d > 1.5 d_targ: beta <- 2 beta       (the step went too far: penalise more)
            if d < d_targ / 1.5: beta <- beta / 2   (too timid: penalise less)

Discrete actions use a categorical policy, continuous ones a Gaussian with a learned log-std;
the Gaussian's samples are clipped to the action space only when they are sent to the
environment (:mod:`pgcourse.rollout`), and log pi is always of the unclipped sample.

What this PPO chooses, where the paper, Stable-Baselines3 (SB3, 2.x) and CleanRL (``ppo.py``,
``ppo_continuous_action.py``) differ or say nothing:

* Advantages are standardised per minibatch, with the sample standard deviation, as SB3 and
  CleanRL do (the paper does not say): ``returns.normalize(adv, ddof=1)``.
* Gradients are clipped to norm 0.5 for each network separately; SB3 and CleanRL clip one norm
  over all parameters, the paper clips nothing.
* Orthogonal initialisation only for the actor's last layer (gain 0.01, so that the policy
  starts near uniform or near a zero mean); the hidden layers and the critic keep PyTorch's
  default.  SB3 and CleanRL initialise every layer orthogonally (gain sqrt(2) for hidden
  layers, 0.01 for the policy head, 1 for the value head).
* Actor and critic are separate networks with separate step sizes (``lr``, ``value_lr``) in one
  Adam (the paper separates them on MuJoCo and shares a trunk on Atari).
* No value clipping (SB3's default too; CleanRL clips the value loss by default).
* No KL early stop by default: ``target_kl`` switches on SB3's rule (CleanRL's stops after a
  whole epoch instead).
* No observation or reward normalisation (SB3 has it as a wrapper, off by default; CleanRL's
  continuous-action script normalises both).
* The entropy term c_2 H of the paper's objective (section 5) is ``entropy_coef``, 0 by default
  (SB3's default; CleanRL's discrete script uses 0.01); a constant step size (CleanRL anneals it).
* The logged ``policy_loss``, ``value_loss``, ``approx_kl``, ``clip_fraction`` and
  ``clip_active_fraction`` are means over the minibatches of the last epoch, each measured before
  its step (:func:`ppo_update`).  SB3 reports approx_kl so, and averages its losses and its clip
  fraction over the minibatches of all epochs; CleanRL averages its clip fraction over all epochs
  too.
"""

import dataclasses

import numpy as np
import torch
from torch.distributions import kl_divergence

from pgcourse import returns
from pgcourse.algos.onpolicy import advantages_and_targets, approx_kl, explained_variance, minibatches
from pgcourse.algos.run import Run, RunConfig, adam
from pgcourse.policies import detached, select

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
    """c_v (the paper's c_1), weight of the critic's squared error."""
    entropy_coef: float = 0.0
    """c_2, weight of the entropy bonus c_2 H[pi_theta(.|s_t)] of the paper's objective (its
    section 5); 0, SB3's default, leaves it out."""
    target_kl: float | None = None
    """Stop an iteration's epochs at the first minibatch whose ``approx_kl`` (measured before its
    step) exceeds 1.5 target_kl, SB3's rule (None: never stop early, the paper's Algorithm 1)."""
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
    """The fraction of steps whose ratio w_t lies outside [1 - eps, 1 + eps], whatever the sign
    of A_hat_t: how far the update has moved the policy (the quantity SB3 and CleanRL report)."""
    w = torch.exp(log_probs - old_log_probs)
    return ((w - 1).abs() > clip).float().mean()


def clip_active_fraction(log_probs, old_log_probs, advantages, clip):
    """The fraction of steps whose clipped term is the one the minimum picks and is flat: w_t > 1 + eps
    with A_t > 0, or w_t < 1 - eps with A_t < 0.  Their gradient is zero: they have stopped pulling.

    A step outside the range on the other side (w_t > 1 + eps with A_t < 0, say) still has the
    gradient of w_t A_t, which pulls it back; :func:`clip_fraction` counts it, this does not.
    Only the signs of ``advantages`` matter: pass the A_t the loss used (standardised, if it
    standardised them).

    Book: Chapter 8, section tr-ppo (the clipped objective and its gradient).
    """
    w = torch.exp(log_probs - old_log_probs)
    active = ((advantages > 0) & (w > 1 + clip)) | ((advantages < 0) & (w < 1 - clip))
    return active.float().mean()


def minibatch_loss(policy, critic, data, idx, advantages, value_targets, old_dist, config, beta):
    """PPO's loss on the steps ``idx`` of a flat torch batch ``data``, and its diagnostics.

    loss = -L^CLIP (or -(L^IS - beta KL)) + c_v (V_phi(s_t) - R_hat_t)^2 - c_2 H[pi_theta(.|s_t)],
    means over the minibatch.  The diagnostics are measured in this forward pass, before the
    gradient step: ``policy_loss``, ``value_loss``, ``approx_kl``, ``clip_fraction`` and
    ``clip_active_fraction`` (with the advantages as the loss used them).
    """
    dist = policy(data.obs[idx])
    log_probs, old_log_probs = dist.log_prob(data.actions[idx]), data.log_probs[idx]
    adv = advantages[idx]
    if config.normalize_advantages and len(idx) > 1:
        adv = returns.normalize(adv, ddof=1)  # the sample std, as SB3 and CleanRL
    if config.objective == "clip":
        policy_loss = clipped_surrogate_loss(log_probs, old_log_probs, adv, config.clip)
    else:
        kl = kl_divergence(select(old_dist, idx), dist).mean()
        policy_loss = kl_penalty_loss(log_probs, old_log_probs, adv, kl, beta)
    value_loss = (critic(data.obs[idx]) - value_targets[idx]).pow(2).mean()
    loss = policy_loss + config.value_coef * value_loss - config.entropy_coef * dist.entropy().mean()
    with torch.no_grad():
        stats = {"policy_loss": policy_loss.item(), "value_loss": value_loss.item(),
                 "approx_kl": approx_kl(old_log_probs, log_probs).item(),
                 "clip_fraction": clip_fraction(log_probs, old_log_probs, config.clip).item(),
                 "clip_active_fraction": clip_active_fraction(log_probs, old_log_probs, adv, config.clip).item()}
    return loss, stats


def ppo_update(policy, critic, optimizer, data, advantages, value_targets, config, beta, generator):
    """The epochs of minibatch steps on one flat torch batch ``data`` (T*N rows, ``Batch.flatten``).

    Returns a dict of diagnostics: ``policy_loss``, ``value_loss``, ``approx_kl``,
    ``clip_fraction`` and ``clip_active_fraction``, each the mean over the minibatches of the last
    epoch that ran, measured before each minibatch's step; over the whole batch after the update,
    ``kl`` (exact mean KL(pi_old || pi_theta), which drives beta) and ``entropy``; and
    ``gradient_steps``, the minibatch steps taken (fewer than epochs x minibatches when
    ``target_kl`` stopped the update).
    """
    with torch.no_grad():
        old_dist = detached(policy(data.obs))
    steps, stopped = 0, False
    for _ in range(config.epochs):
        epoch_stats = []
        for idx in minibatches(len(data.rewards), config.minibatch_size, generator):
            loss, stats = minibatch_loss(policy, critic, data, idx, advantages, value_targets, old_dist, config, beta)
            epoch_stats.append(stats)
            # SB3's early stop: this minibatch's step would take pi_theta too far from pi_old.
            stopped = config.target_kl is not None and stats["approx_kl"] > 1.5 * config.target_kl
            if stopped:
                break
            optimizer.zero_grad()
            loss.backward()
            if config.max_grad_norm is not None:
                torch.nn.utils.clip_grad_norm_(policy.parameters(), config.max_grad_norm)
                torch.nn.utils.clip_grad_norm_(critic.parameters(), config.max_grad_norm)
            optimizer.step()
            steps += 1
        if stopped:
            break
    with torch.no_grad():
        dist = policy(data.obs)
        return {**{key: float(np.mean([s[key] for s in epoch_stats])) for key in epoch_stats[0]},
                "kl": kl_divergence(old_dist, dist).mean().item(),
                "entropy": dist.entropy().mean().item(), "gradient_steps": steps}


def train(env_id, config=Config(), seed=0):
    """Train an actor and a critic with PPO; return ``(policy, history)``.

    ``config`` defaults to CartPole-v1's settings; :func:`default_config` has Pendulum-v1's.
    ``history`` has one row per iteration: ``iteration``, ``step``, ``mean_return`` (episodes that
    finished in the iteration, NaN if none), the diagnostics of :func:`ppo_update` (``kl``,
    ``approx_kl``, ``clip_fraction``, ``clip_active_fraction``, ``policy_loss``, ``value_loss``,
    ``entropy``, ``gradient_steps``), ``beta`` (the coefficient used in the iteration; NaN for
    "clip"), ``explained_variance``, ``episodes``, ``wall_time`` (seconds of training,
    evaluations excluded), and ``eval_return`` where an evaluation was made.
    """
    if config.objective not in ("clip", "kl"):
        raise ValueError(f"objective must be 'clip' or 'kl', not {config.objective!r}")
    with Run("ppo", env_id, config, seed, num_envs=config.num_envs) as run:
        continuous = hasattr(run.envs.single_action_space, "low")
        policy = run.make_policy(config.hidden, **({"log_std_init": config.log_std_init} if continuous else {}))
        critic = run.make_critic(config.hidden)
        value_lr = config.lr if config.value_lr is None else config.value_lr
        optimizer = adam((policy, config.lr), (critic, value_lr))
        generator = torch.Generator().manual_seed(seed)  # the minibatch order
        beta = config.beta_init
        while not run.done():
            # Collect T steps of each env with pi_old; estimate A_hat_t and R_hat_t once.
            batch = run.collector.segment(policy, config.n_steps, value_fn=critic)
            advantages, value_targets = advantages_and_targets(batch, config.gamma, config.lam)

            # Update: epochs of minibatch steps on the flat batch; then adapt beta ("kl").
            data = batch.flatten().to_torch()
            adv_t, targets_t = (torch.as_tensor(x.reshape(-1), dtype=torch.float32) for x in (advantages, value_targets))
            stats = ppo_update(policy, critic, optimizer, data, adv_t, targets_t, config, beta, generator)
            row_beta = beta if config.objective == "kl" else np.nan
            if config.objective == "kl":
                beta = update_beta(beta, stats["kl"], config.kl_target)
            run.log({**stats, "beta": row_beta,
                     "explained_variance": explained_variance(batch.values, value_targets)}, policy, batch)
        return policy, run.table()
