r"""REINFORCE (Williams, 1992): the Monte Carlo policy gradient.

Book: Chapter 3 (Algorithms 1-3) and Chapter 4 (Algorithm 4, the normalised returns).

Pseudocode (batched; one iteration is one gradient step)::

    initialise the policy parameters theta
    while fewer than total_steps environment steps have been taken:
        run pi_theta for m whole episodes tau^(1), ..., tau^(m)      (num_envs copies in parallel)
        for every step t of every episode i compute the weight psi_t^(i):
            Algorithm 1  "return"        psi_t = R(tau)  = sum_{t'=0}^{T-1} r_t'
            Algorithm 2  "reward_to_go"  psi_t = G_t     = sum_{t'=t}^{T-1} r_t'
            Algorithm 3  "discounted"    psi_t = G_t^gamma = sum_{t'=t}^{T-1} gamma^(t'-t) r_t'
        (optionally, Algorithm 4: psi <- (psi - mean(psi)) / std(psi) over the batch)
        surrogate  L(theta) = (1/N) sum_{i,t} log pi_theta(a_t^(i) | s_t^(i)) psi_t^(i)
                   (N = number of steps in the batch; psi is a constant)
        theta <- Adam step on -L(theta)          # grad L is the policy-gradient estimate

Williams's per-step form, Delta theta = alpha grad_theta log pi_theta(a_t | s_t) G_t, is the same
update applied one step at a time; summing it over a batch before applying it is what the
surrogate does in one backward pass.

Works for discrete actions (softmax over the logits of an MLP) and continuous ones (a diagonal
Gaussian with a learned log-std), both from :func:`pgcourse.policies.make_policy`.
"""

import dataclasses

import numpy as np
import torch

from pgcourse import returns
from pgcourse.algos.run import Run, RunConfig, adam

DEFAULT_ENV = "CartPole-v1"
ESTIMATORS = ("return", "reward_to_go", "discounted")


@dataclasses.dataclass
class Config(RunConfig):
    """Settings of REINFORCE; the defaults learn CartPole-v1 in about 100k steps.

    The settings every algorithm has (``total_steps``, ``eval_every_steps``, ``eval_episodes``,
    ``stop_return``, ``progress``) are those of :class:`pgcourse.algos.run.RunConfig`.
    """

    estimator: str = "reward_to_go"
    """psi_t: "return" (Algorithm 1), "reward_to_go" (Algorithm 2), "discounted" (Algorithm 3)."""
    gamma: float = 0.99
    """Discount of the "discounted" estimator (the other two use gamma = 1)."""
    normalize: bool = False
    """Standardise psi over the batch (Algorithm 4). Off: plain REINFORCE has no baseline."""
    episodes_per_batch: int = 16
    """m, whole episodes per gradient step."""
    num_envs: int = 8
    """Parallel copies of the environment (``episodes_per_batch`` should be a multiple)."""
    lr: float = 0.01
    """Adam step size for theta."""
    hidden: tuple = (32, 32)
    """Hidden layer widths of the policy network."""


def compute_psi(rewards, episode_ends, estimator="reward_to_go", gamma=0.99):
    r"""The weights psi_t of Algorithms 1-3 for a stream of whole episodes, shape (T,).

    ``"return"``: psi_t = R(tau), the whole return of the episode containing t
    (:func:`pgcourse.returns.trajectory_returns`); ``"reward_to_go"``: psi_t = G_t =
    sum_{t' >= t} r_t' (within the episode); ``"discounted"``: psi_t = sum_{t' >= t} gamma^(t'-t) r_t'
    (both :func:`pgcourse.returns.reward_to_go`).
    """
    rewards = np.asarray(rewards, dtype=np.float64)
    if estimator == "return":
        return returns.trajectory_returns(rewards, episode_ends)
    if estimator == "reward_to_go":
        return returns.reward_to_go(rewards, 1.0, episode_ends)
    if estimator == "discounted":
        return returns.reward_to_go(rewards, gamma, episode_ends)
    raise ValueError(f"unknown estimator {estimator!r}; choose one of {ESTIMATORS}")


def surrogate_loss(log_probs, psi):
    """-L(theta) = -(1/N) sum_t log pi_theta(a_t | s_t) psi_t, the loss whose gradient is -g_hat."""
    return -(log_probs * psi).mean()


def train(env_id, config=Config(), seed=0):
    """Train a policy with REINFORCE; return ``(policy, history)``.

    ``history`` has one row per iteration: ``iteration``, ``step`` (environment steps so far),
    ``mean_return`` (of the episodes of the batch), ``loss``, ``entropy``, ``grad_norm``,
    ``episodes``, ``wall_time`` (seconds of training, evaluations excluded), and ``eval_return``
    where an evaluation was made.
    """
    if config.estimator not in ESTIMATORS:
        raise ValueError(f"unknown estimator {config.estimator!r}; choose one of {ESTIMATORS}")
    with Run("reinforce", env_id, config, seed, num_envs=config.num_envs) as run:
        policy = run.make_policy(config.hidden)
        optimizer = adam((policy, config.lr))
        while not run.done():
            batch = run.collector.episodes(policy, config.episodes_per_batch)
            psi = compute_psi(batch.rewards, batch.episode_ends, config.estimator, config.gamma)
            if config.normalize:
                psi = returns.normalize(psi)

            data = batch.to_torch()
            dist = policy(data.obs)
            loss = surrogate_loss(dist.log_prob(data.actions), torch.as_tensor(psi, dtype=torch.float32))
            optimizer.zero_grad()
            loss.backward()
            grad_norm = torch.nn.utils.get_total_norm([p.grad for p in policy.parameters()])
            optimizer.step()

            run.log({"loss": loss.item(), "entropy": dist.entropy().mean().item(),
                     "grad_norm": grad_norm.item()}, policy, batch)
        return policy, run.table()
