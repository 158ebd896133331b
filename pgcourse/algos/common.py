"""Small pieces the on-policy algorithms share: minibatch iteration, approximate KL, explained variance."""

import contextlib
import dataclasses

import numpy as np
import torch


def minibatches(n, size, generator=None):
    """Index tensors that split ``range(n)`` into shuffled minibatches of ``size`` (the last may be smaller)."""
    order = torch.randperm(n, generator=generator)
    return [order[i : i + size] for i in range(0, n, size)]


def approx_kl(log_probs, old_log_probs):
    r"""An estimate of KL(pi_old || pi_theta) from samples a ~ pi_old: the mean of (w - 1) - log w.

    With w = pi_theta(a|s) / pi_old(a|s), E_old[w - 1] = 0, so this has the expectation of
    E_old[-log w] = KL(pi_old || pi_theta), and every term is >= 0 (log w <= w - 1), which the
    plain mean of -log w is not.
    """
    log_w = log_probs - old_log_probs
    return ((log_w.exp() - 1) - log_w).mean()


def explained_variance(values, targets):
    """1 - Var[targets - values] / Var[targets]: 1 for a perfect critic, 0 for a constant one."""
    values, targets = np.asarray(values), np.asarray(targets)
    var = np.var(targets)
    return float(1.0 - np.var(targets - values) / var) if var > 0 else float("nan")


def flat_batch(t):
    """A torch :class:`pgcourse.rollout.Batch` with its (T, N) axes merged into T*N steps."""
    n = t.rewards.numel()
    fields = {name: getattr(t, name).reshape(n, *getattr(t, name).shape[2:])
              for name in ("obs", "actions", "rewards", "log_probs")}
    return dataclasses.replace(t, **fields)


@contextlib.contextmanager
def scoped_torch(seed):
    """Within the block: one torch thread and torch's global seed ``seed``; both restored after."""
    threads = torch.get_num_threads()
    with torch.random.fork_rng():
        torch.set_num_threads(1)  # small networks run fastest single-threaded
        torch.manual_seed(seed)
        try:
            yield
        finally:
            torch.set_num_threads(threads)
