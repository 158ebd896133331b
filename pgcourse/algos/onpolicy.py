"""Pieces the on-policy algorithms share (A2C, VPG, and the trust-region methods of Chapter 8).

- :func:`explained_variance`, the diagnostic of a critic (Chapter 5, "Actor-critic on CartPole");
- :func:`minibatches`, shuffled minibatch indices over a batch, for algorithms that take several
  gradient steps on one batch of experience;
- :func:`approx_kl`, a sample estimate of KL(pi_old || pi_theta) from log-probabilities, to watch
  (or limit) how far one update moves the policy;
- :func:`flat_batch`, a (T, N) batch as T*N steps, the shape minibatches index.
"""

import dataclasses

import numpy as np
import torch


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


def flat_batch(batch):
    """A torch :class:`pgcourse.rollout.Batch` with the (T, N) axes of ``obs``, ``actions``,
    ``rewards`` and ``log_probs`` merged into one axis of T*N steps (the other fields unchanged)."""
    n = batch.rewards.numel()
    fields = {name: getattr(batch, name).reshape(n, *getattr(batch, name).shape[2:])
              for name in ("obs", "actions", "rewards", "log_probs")}
    return dataclasses.replace(batch, **fields)
