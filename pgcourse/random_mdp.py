r"""A small random MDP whose values are known exactly: the test bed of Chapters 5 and 6.

Episodes end at every step with probability ``p_end`` (the transition matrix is sub-stochastic:
``P[s, a].sum() == 1 - p_end``), rewards are the mean reward ``R[s, a]`` plus Gaussian noise, and a
fixed stochastic policy ``pi`` comes with its exact values from the linear Bellman equations.
:func:`gae_moments` gives the exact mean and variance of the GAE advantage for any critic
(Chapter 6, section "Bias and variance, exactly").
"""

import numpy as np


class RandomMDP:
    """A small episodic MDP with exact values for a fixed policy pi(a|s)."""

    def __init__(self, n_states=6, n_actions=2, gamma=0.95, p_end=0.1, reward_noise=0.5, seed=0):
        rng = np.random.default_rng(seed)
        self.S, self.A, self.gamma, self.reward_noise = n_states, n_actions, gamma, reward_noise
        # P[s, a, s'] sums to 1 - p_end over s': the rest is the probability of terminating.
        self.P = rng.dirichlet(0.5 * np.ones(n_states), size=(n_states, n_actions)) * (1 - p_end)
        self.R = rng.normal(1.0, 0.5, size=(n_states, n_actions))     # mean reward r(s, a)
        self.pi = rng.dirichlet(np.ones(n_actions), size=n_states)    # the fixed policy
        self.V, self.Q = self.values(self.pi)

    def values(self, pi):
        """Exact V^pi and Q^pi of a policy pi[s, a] (the fixed one or any other)."""
        P_pi = np.einsum("sa,sat->st", pi, self.P)
        r_pi = (pi * self.R).sum(axis=1)
        V = np.linalg.solve(np.eye(self.S) - self.gamma * P_pi, r_pi)  # V = r_pi + gamma P_pi V
        return V, self.R + self.gamma * self.P @ V                      # Q = r + gamma P V

    def rollouts(self, s, a, horizon, rng, pi=None):
        """Run a policy (default: the fixed pi) from states s and first actions a (arrays of length M).

        Returns states (horizon + 1, M), actions, rewards and ``ended`` (horizon, M each); ``ended``
        is true at the termination step and at every padding step after it.
        """
        pi = self.pi if pi is None else pi
        M = len(s)
        alive = np.ones(M, dtype=bool)
        cum_P = np.concatenate([self.P, 1 - self.P.sum(-1, keepdims=True)], -1).cumsum(-1)
        cum_pi = pi.cumsum(-1)
        states = np.zeros((horizon + 1, M), dtype=int)
        actions = np.zeros((horizon, M), dtype=int)
        rewards = np.zeros((horizon, M))
        ended = np.zeros((horizon, M), dtype=bool)
        states[0] = s
        for t in range(horizon):
            actions[t] = a
            noise = self.reward_noise * rng.standard_normal(M)
            rewards[t] = np.where(alive, self.R[s, a] + noise, 0.0)
            nxt = (rng.random(M)[:, None] > cum_P[s, a]).sum(-1)      # index S means "terminate"
            ended[t] = ~alive | (nxt >= self.S)
            alive &= nxt < self.S
            s = np.where(alive, np.minimum(nxt, self.S - 1), 0)
            states[t + 1] = s
            a = np.minimum((rng.random(M)[:, None] > cum_pi[s]).sum(-1), self.A - 1)
        return states, actions, rewards, ended


def gae_moments(mdp, critic, lam):
    r"""Exact mean and variance of the GAE(gamma, lam) advantage of step t given (s_t, a_t).

    With kappa = gamma lam and the episode running to its end, the estimator obeys
    A_t = delta_t + kappa A_{t+1} (A_{t+1} = 0 after a termination). Conditioning on (s, a) and
    then on s_{t+1} gives two linear equations on the state-action pairs,

        m(s,a) = R(s,a) - V(s) + sum_s' P(s'|s,a) [gamma V(s') + kappa mbar(s')]
        q(s,a) = sigma_r^2 + p_end(s,a) (R(s,a) - V(s))^2
                 + sum_s' P(s'|s,a) [d(s,a,s')^2 + 2 kappa d(s,a,s') mbar(s') + kappa^2 qbar(s')]

    for the first and second moments, with d = R(s,a) + gamma V(s') - V(s), mbar(s) =
    sum_a pi(a|s) m(s,a) (likewise qbar), V = ``critic`` and sigma_r the reward noise; the noise of
    r_t is independent of everything after s_{t+1}, so it enters only through sigma_r^2.
    Returns ``(mean, variance)``, arrays of shape (S, A).
    """
    S, A, g, k = mdp.S, mdp.A, mdp.gamma, mdp.gamma * lam
    V = np.asarray(critic, dtype=float)
    # K[(s,a), (s',a')] = P(s'|s,a) pi(a'|s'): the sub-stochastic chain on state-action pairs.
    K = (mdp.P[:, :, :, None] * mdp.pi[None, None, :, :]).reshape(S * A, S * A)
    P = mdp.P.reshape(S * A, S)
    R, V_s = mdp.R.reshape(-1), np.repeat(V, A)
    m = np.linalg.solve(np.eye(S * A) - k * K, R - V_s + g * P @ V)
    mbar = (mdp.pi * m.reshape(S, A)).sum(1)
    d = R[:, None] + g * V[None, :] - V_s[:, None]                  # d[(s,a), s']
    p_end = 1.0 - P.sum(1)
    b = (mdp.reward_noise ** 2 + p_end * (R - V_s) ** 2
         + (P * (d ** 2 + 2 * k * d * mbar[None, :])).sum(1))
    q = np.linalg.solve(np.eye(S * A) - k ** 2 * K, b)
    return m.reshape(S, A), (q - m ** 2).reshape(S, A)
