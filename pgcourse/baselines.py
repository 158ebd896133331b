r"""Baselines for the policy gradient, and the tools to measure what they do to its variance.

For a batch of whole episodes the policy-gradient estimate with a baseline is

    g_hat = (1/m) sum_i sum_t grad_theta log pi_theta(a_t^(i) | s_t^(i)) (G_t^(i) - b_t^(i)),

and it stays unbiased for any b_t that does not depend on a_t or on anything after it
(E_{a ~ pi(.|s)}[grad_theta log pi_theta(a | s)] = 0). This module has the baselines Chapter 4
compares:

=============================  ==========================================================
``constant_baseline``          b = mean of the returns (Algorithm 4, standardised over the batch,
                               is :func:`pgcourse.returns.normalize`)
``optimal_constant_baseline``  b = sum_i |grad log P(tau_i)|^2 R_i / sum_i |grad log P(tau_i)|^2
                               (:func:`pgcourse.score.optimal_constant_baseline` itself)
``time_baseline``              b_t = mean of G_t over the episodes still running at time t
``ValueBaseline``              b(s_t) = V_phi(s_t), a network fitted by regression on G_t
=============================  ==========================================================

A baseline estimated from the same batch it is used on depends weakly on every episode of
that batch, including the one it is subtracted from; the bias this introduces shrinks like
1/m. Fitting it on an earlier batch (as :mod:`pgcourse.algos.vpg` does: advantages first,
refit second) removes the dependence.

To measure variances, :func:`episode_gradients` computes each episode's contribution
g^(i) = sum_t grad_theta log pi_theta(a_t | s_t) psi_t, for one or several choices of psi at once.
"""

import numpy as np
import torch
from torch.func import functional_call

from pgcourse.algos.onpolicy import minibatches
from pgcourse.policies import ValueMLP
from pgcourse.score import optimal_constant_baseline  # the one implementation (Chapters 2 and 4)
from pgcourse.score import per_sample_scores

__all__ = [
    "constant_baseline",
    "optimal_constant_baseline",
    "time_baseline",
    "ValueBaseline",
    "step_scores",
    "episode_gradients",
    "trajectory_scores",
]


def _episode_ids(episode_ends):
    ends = np.asarray(episode_ends, dtype=bool)
    return np.concatenate([[0], np.cumsum(ends[:-1])]).astype(np.int64)


def _numpy(x):
    if isinstance(x, torch.Tensor):
        return x.detach().cpu().numpy()
    return np.asarray(x)


def _like(result, reference):
    """numpy in, numpy out; torch in, torch out (float dtype of the reference)."""
    if isinstance(reference, torch.Tensor):
        return torch.as_tensor(result, dtype=reference.dtype, device=reference.device)
    return np.asarray(result, dtype=np.float64)


def constant_baseline(returns):
    """b = the mean of ``returns`` (the returns R(tau) of the episodes, or the G_t of all steps).

    Book: Chapter 4, section baselines-constant.
    """
    return float(_numpy(returns).mean())


def time_baseline(returns, episode_ends):
    """b_t = mean of G_t over the episodes of the batch that are still running at time t.

    Book: Chapter 4, section baselines-time-state.

    ``returns`` (T,) are the reward-to-go values G_t of a stream of whole episodes and
    ``episode_ends`` (T,) marks their last steps; the result has shape (T,), the baseline of each
    step. Whether an episode is still running at time t is decided before a_t, so b_t is a valid
    baseline.
    """
    G = _numpy(returns).astype(np.float64)
    ids = _episode_ids(_numpy(episode_ends))
    starts = np.flatnonzero(np.r_[True, np.diff(ids) > 0])
    t = np.arange(len(G)) - starts[ids]  # time index of each step within its episode
    b = np.bincount(t, weights=G) / np.bincount(t)
    return _like(b[t], returns)


class ValueBaseline:
    """b(s) = V_phi(s), a :class:`pgcourse.policies.ValueMLP` fitted by regression on returns.

    The critic of the methods that fit it on its own, after the policy step (Chapter 4's
    Algorithm 5, :mod:`pgcourse.algos.vpg`, :mod:`pgcourse.algos.trpo`); A2C and PPO train the
    same network (``Run.make_critic``) in one loss with the actor instead.  ``fit(obs, targets)``
    runs ``epochs`` passes of minibatch Adam (:func:`pgcourse.algos.onpolicy.minibatches`) on the
    mean squared error (1/N) sum_t (V_phi(s_t) - R_hat_t)^2; calling the baseline on observations
    returns V_phi(s) as a numpy array (no gradient), or a tensor if given a tensor.
    """

    def __init__(self, obs_dim, hidden=(64, 64), lr=1e-3, epochs=5, minibatch_size=256, seed=0):
        # The initial phi depends on ``seed`` alone, not on what was drawn before: Chapter 4 fits
        # baselines outside a training run, and inside one the policy's draws do not move it.
        with torch.random.fork_rng():
            torch.manual_seed(seed)
            self.net = ValueMLP(obs_dim, hidden)
        self.optimizer = torch.optim.Adam(self.net.parameters(), lr=lr)
        self.epochs = epochs
        self.minibatch_size = minibatch_size
        self.generator = torch.Generator().manual_seed(seed)  # the minibatch order

    def __call__(self, obs):
        with torch.no_grad():
            v = self.net(torch.as_tensor(_numpy(obs), dtype=torch.float32))
        return v if isinstance(obs, torch.Tensor) else v.numpy()

    def fit(self, obs, targets):
        """Regress V_phi(s_t) on ``targets`` (e.g. G_t); returns the last epoch's mean loss."""
        obs = torch.as_tensor(_numpy(obs), dtype=torch.float32)
        targets = torch.as_tensor(_numpy(targets), dtype=torch.float32)
        for _ in range(self.epochs):
            total = 0.0
            for idx in minibatches(len(obs), self.minibatch_size, self.generator):
                loss = (self.net(obs[idx]) - targets[idx]).pow(2).mean()
                self.optimizer.zero_grad()
                loss.backward()
                self.optimizer.step()
                total += loss.item() * len(idx)
        return total / len(obs)


def step_scores(policy, obs, actions):
    """Per-step scores grad_theta log pi_theta(a_t | s_t), one flattened row per step: (T, d).

    Book: Chapter 2, section score-autodiff (the score of a network policy, by autodiff).

    :func:`pgcourse.score.per_sample_scores` with the module's parameters as theta, the actions
    as samples and the observations as their inputs; the parameters are concatenated in the
    order of ``policy.named_parameters()``.
    """
    params = dict(policy.named_parameters())
    obs = torch.as_tensor(_numpy(obs), dtype=torch.float32)
    actions = torch.as_tensor(_numpy(actions))

    def dist_fn(p, s):  # pi_theta(. | s) for one state, as a batch of one (as the policy expects)
        return functional_call(policy, p, (s.unsqueeze(0),))

    scores = per_sample_scores(dist_fn, params, actions, inputs=obs)
    return torch.cat([scores[k].reshape(len(obs), -1) for k in params], dim=1)


def episode_gradients(policy, obs, actions, episode_ends, psi, chunk=2048):
    r"""Each episode's contribution g^(i) = sum_t grad_theta log pi_theta(a_t | s_t) psi_t.

    ``obs``, ``actions``, ``episode_ends`` describe a stream of m whole episodes (T steps); ``psi``
    has shape (T,) or (T, K) for K choices of the weights at once. Returns a numpy array of shape
    (m, d), or (K, m, d). The batch estimate is the mean over episodes,
    g_hat = mean_i g^(i), and the covariance of g_hat is Cov(g^(i)) / m.
    """
    psi = np.asarray(_numpy(psi), dtype=np.float64)
    single = psi.ndim == 1
    psi = psi[:, None] if single else psi
    ids = torch.as_tensor(_episode_ids(_numpy(episode_ends)))
    m, n_psi = int(ids[-1]) + 1, psi.shape[1]
    psi = torch.as_tensor(psi)
    out = None
    for start in range(0, len(psi), chunk):
        sl = slice(start, start + chunk)
        scores = step_scores(policy, _numpy(obs)[sl], _numpy(actions)[sl]).double()  # (c, d)
        if out is None:
            out = torch.zeros(n_psi, m, scores.shape[1], dtype=torch.float64)
        for k in range(n_psi):
            out[k].index_add_(0, ids[sl], scores * psi[sl, k : k + 1])
    out = out.numpy()
    return out[0] if single else out


def trajectory_scores(policy, obs, actions, episode_ends):
    """grad_theta log P(tau_i | theta) = sum_t grad_theta log pi_theta(a_t | s_t) per episode: (m, d)."""
    return episode_gradients(policy, obs, actions, episode_ends, np.ones(len(_numpy(episode_ends))))
