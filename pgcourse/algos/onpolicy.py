"""Pieces the on-policy algorithms share (VPG, A2C, and the trust-region methods of Chapter 8).

Each of their ``train()`` loops is collect -> estimate -> update: the collector of
:class:`pgcourse.algos.run.Run` gives a :class:`pgcourse.rollout.Batch`, the functions here turn
it into advantages, targets and minibatches, and the module's own update is all that is left.

- :func:`advantages_and_targets`, A_hat_t and the critic's targets R_hat_t of a batch (Monte Carlo
  or GAE), the estimate step of every actor-critic here;
- :func:`explained_variance`, the diagnostic of a critic (Chapter 5, "Actor-critic on CartPole");
- :func:`minibatches`, shuffled minibatch indices over a batch, for algorithms that take several
  gradient steps on one batch of experience;
- :func:`approx_kl`, a sample estimate of KL(pi_old || pi_theta) from log-probabilities, to watch
  (or limit) how far one update moves the policy.

A (T, N) batch becomes T*N rows for minibatches with :meth:`pgcourse.rollout.Batch.flatten`.
"""

import numpy as np
import torch

from pgcourse import returns


def advantages_and_targets(batch, gamma, lam=None, advantage_fn=None):
    r"""$\hat A_t$ and the value targets $\hat R_t = \hat A_t + V_\phi(s_t)$ of a batch whose
    ``values`` and ``next_values`` are set; arrays of the shape of ``batch.rewards``.

    ``lam=None``: $\hat A_t = G^\gamma_t - V_\phi(s_t)$, the discounted reward-to-go minus the
    baseline (Chapter 4, Algorithm 5; :func:`pgcourse.returns.monte_carlo_advantages`), and the
    targets are $G^\gamma_t$.  ``lam`` a number: GAE($\gamma$, $\lambda$) (Chapter 6, section
    gae-definition) through ``advantage_fn`` (:func:`pgcourse.returns.gae`, or a replacement with its
    arguments), and the targets are the $\lambda$-returns.  Either way an episode cut off by the
    time limit bootstraps from V(final observation) while a terminated one does not
    (``batch.next_values`` is 0 there), and no sum crosses ``batch.episode_ends``.

    Book: Chapter 4, section baselines-vpg (Monte Carlo), Chapter 6, section gae-definition (GAE).
    """
    if lam is None:
        A = returns.monte_carlo_advantages(batch.rewards, batch.values, batch.next_values, gamma,
                                           batch.episode_ends)
    else:
        A = (advantage_fn or returns.gae)(batch.rewards, batch.values, batch.next_values, gamma, lam,
                         episode_ends=batch.episode_ends)
    return A, A + batch.values


def explained_variance(values, targets):
    r"""$1 - \operatorname{Var}[\hat R_t - V_\phi(s_t)] / \operatorname{Var}[\hat R_t]$: 1 for a perfect
    critic, 0 for one that predicts the mean, negative for one worse than that (NaN if the
    targets do not vary).

    Book: Chapter 5, section ac-a2c (the critic's diagnostic in "A2C on CartPole").
    """
    values, targets = np.asarray(values, np.float64), np.asarray(targets, np.float64)
    var = np.var(targets)
    return float(1.0 - np.var(targets - values) / var) if var > 0 else float("nan")


def minibatches(n, minibatch_size, generator=None):
    """Indices of one pass over ``n`` samples in a random order, ``minibatch_size`` at a time.

    A list of index tensors; the last one is smaller when ``minibatch_size`` does not divide ``n``.
    Index a flattened batch with them: ``obs.reshape(n, -1)[idx]``.
    """
    order = torch.randperm(n, generator=generator)
    return list(order.split(minibatch_size))


def approx_kl(old_log_probs, log_probs):
    r"""Sample estimate of $\mathrm{KL}(\pi_\text{old} \,\|\, \pi_\theta)$ from actions drawn from
    $\pi_\text{old}$: the mean of $(w_t - 1) - \log w_t$, $w_t = \pi_\theta(a_t|s_t) / \pi_\text{old}(a_t|s_t)$.

    Each term is $\ge 0$, and its expectation under $\pi_\text{old}$ is the KL divergence, since
    $\mathbb{E}_{\pi_\text{old}}[w_t] = 1$; it has a lower variance than the mean of
    $-\log w_t$, which is unbiased too but can be negative. Tensors in, a tensor out.
    """
    log_w = log_probs - old_log_probs
    return (log_w.exp() - 1.0 - log_w).mean()
