"""Potential-based reward shaping, and dynamic programming for small tabular MDPs.

Shaping replaces every reward by

    r~_t = r_t + gamma * Phi(s_{t+1}) - Phi(s_t),      with Phi(s_{t+1}) = 0 if s_{t+1} is terminal,

for a potential Phi of the state alone (Ng, Harada & Russell, 1999). Along an episode that ends
in a terminal state s_T the shaped rewards telescope,

    sum_t gamma^t r~_t = sum_t gamma^t r_t - Phi(s_0),

so every policy's value drops by the same Phi(s_0): V~ = V - Phi, Q~ = Q - Phi, A~ = A, and the
optimal policies do not change.

What is here:

* ``PotentialShaping(env, potential, gamma)`` -- a gymnasium wrapper that shapes the rewards of
  any environment as above (terminal and truncated steps are told apart; see its docstring).
* ``shaped_reward_model(R, potential, gamma, terminal)`` -- the same transformation applied to a
  tabular reward array R[s, a, s'].
* ``value_iteration(P, R, gamma, terminal)`` -- V*, a greedy optimal policy and the number of
  sweeps it took::

      V <- 0
      repeat
          Q[s, a] <- sum_{s'} P[s, a, s'] (R[s, a, s'] + gamma V[s'])    (V[s'] = 0 if terminal)
          V_new[s] <- max_a Q[s, a]
      until max_s |V_new[s] - V[s]| <= tol
      return V, argmax_a Q, number of sweeps

* ``policy_evaluation(P, R, gamma, policy, terminal)`` -- exact V^pi and Q^pi of a tabular policy,
  by solving the linear Bellman equations V = r_pi + gamma P_pi V.
* ``chain_reinforce(env, total_steps, lr, gamma, seed)`` -- a small tabular softmax REINFORCE
  for the chain MDP (``pgcourse/Chain-v0``), used to measure how much a potential speeds up
  learning::

      theta[s, a] <- 0  (uniform policy)
      repeat until total_steps environment steps
          run one episode with pi_theta(a|s) = softmax(theta[s])_a
          G^gamma_t <- sum_{t' >= t} gamma^(t'-t) r_{t'}       (rewards as the env gives them)
          theta[s_t] <- theta[s_t] + lr * G^gamma_t * (onehot(a_t) - pi_theta(.|s_t))   for every t
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import gymnasium as gym

from pgcourse.history import History
from pgcourse.returns import reward_to_go


# ---------------------------------------------------------------------------------------------
# The wrapper
# ---------------------------------------------------------------------------------------------
class PotentialShaping(gym.Wrapper):
    """Replace each reward r by ``r + gamma * Phi(s') - Phi(s)``.

    Parameters
    ----------
    env : gymnasium.Env
        The environment to shape.
    potential : callable or array
        ``Phi``. Either a function of the observation, ``potential(obs) -> float``, or (for a
        ``Discrete`` observation space) an array with one entry per observation index.
    gamma : float
        The discount of the learner that will use the shaped rewards. Invariance needs the same
        gamma in the shaping term as in the return the learner maximises.

    Terminal states have potential zero. ``Phi(s')`` is replaced by 0 whenever the step
    *terminates* the episode, whatever ``potential`` says about that state. The shaped return
    of an episode ending in s_T is ``G - Phi(s_0) + gamma^T Phi(s_T)``; the last term would
    depend on which terminal state was reached and when, i.e. it would be a genuine extra reward
    that can change the optimal policy (a large potential at a bad terminal state would pay the
    learner to end there). With ``Phi(s_T) = 0`` only ``-Phi(s_0)`` is left, which no action can
    change. (It is also what the infinite-horizon view gives: a terminal state is absorbing, and
    the never-simulated shaped rewards ``(gamma - 1) Phi(s_T)`` of its self-loop sum to exactly
    ``-gamma^T Phi(s_T)``.)

    Truncation is not termination. When a time limit cuts the episode (``truncated=True``,
    ``terminated=False``), ``s'`` is an ordinary state the process would have continued from, so
    its potential is kept: ``r~ = r + gamma Phi(s') - Phi(s)``. A learner that bootstraps at the
    cut from ``V~(s') = V(s') - Phi(s')`` then gets the target
    ``r~ + gamma V~(s') = r + gamma V(s') - Phi(s)``, the unshaped target minus the baseline
    ``Phi(s)``, as it should; zeroing ``Phi(s')`` there would add a spurious reward
    ``-gamma Phi(s')`` that depends on where the clock ran out. (For a Monte Carlo learner the
    kept term ``gamma^T Phi(s_T)`` acts as an estimate of the value of the part of the episode
    that was cut off, which is exact when ``Phi = V``.) If a step both terminates and truncates,
    termination wins.

    The unshaped reward of each step is passed on in ``info["unshaped_reward"]`` so that the true
    return can still be measured.
    """

    def __init__(self, env: gym.Env, potential, gamma: float):
        super().__init__(env)
        if not 0.0 <= gamma <= 1.0:
            raise ValueError(f"gamma must be in [0, 1], got {gamma}")
        self.gamma = float(gamma)
        if callable(potential):
            self._potential_fn = potential
        else:
            table = np.asarray(potential, dtype=float)
            space = env.observation_space
            if not isinstance(space, gym.spaces.Discrete):
                raise TypeError("an array potential needs a Discrete observation space; "
                                "pass a function potential(obs) instead")
            if table.shape != (space.n,):
                raise ValueError(f"potential array must have shape ({space.n},), got {table.shape}")
            self._potential_fn = lambda obs: table[int(obs) - space.start]
        self._last_potential = None  # Phi(s_t) of the current state; None before reset()

    def potential(self, obs) -> float:
        """Phi(obs) as a float (without the terminal convention)."""
        return float(self._potential_fn(obs))

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._last_potential = self.potential(obs)
        return obs, info

    def step(self, action):
        if self._last_potential is None:
            raise RuntimeError("call reset() before step()")
        obs, reward, terminated, truncated, info = self.env.step(action)
        next_potential = 0.0 if terminated else self.potential(obs)
        shaped = float(reward) + self.gamma * next_potential - self._last_potential
        self._last_potential = next_potential
        info = dict(info, unshaped_reward=reward)
        return obs, shaped, terminated, truncated, info


def shaped_reward_model(R, potential, gamma, terminal=None):
    """Shaped rewards of a tabular MDP: ``R~[s, a, s'] = R[s, a, s'] + gamma Phi(s') - Phi(s)``.

    ``R`` has shape (S, A, S); ``potential`` (the table of Phi) shape (S,). Potentials of terminal
    states are taken as 0 (as in :class:`PotentialShaping`), so the absorbing self-loops keep
    reward 0.  (The book keeps ``phi`` for a critic's parameters, hence the name.)
    """
    R = np.asarray(R, dtype=float)
    Phi = np.asarray(potential, dtype=float)
    if R.ndim != 3 or Phi.shape != (R.shape[0],):
        raise ValueError(f"need R of shape (S, A, S) and potential of shape (S,), got {R.shape}, {Phi.shape}")
    if terminal is not None:
        Phi = np.where(np.asarray(terminal, dtype=bool), 0.0, Phi)
    return R + gamma * Phi[None, None, :] - Phi[:, None, None]


# ---------------------------------------------------------------------------------------------
# Dynamic programming on small tabular MDPs
# ---------------------------------------------------------------------------------------------
def _check_model(P, R, terminal):
    P = np.asarray(P, dtype=float)
    R = np.asarray(R, dtype=float)
    if P.ndim != 3 or P.shape[0] != P.shape[2]:
        raise ValueError(f"P must have shape (S, A, S), got {P.shape}")
    if R.shape == P.shape[:2]:  # expected rewards R[s, a]: spread over s' so one formula serves
        R = np.broadcast_to(R[:, :, None], P.shape)
    if R.shape != P.shape:
        raise ValueError(f"R must have shape {P.shape} (or {P.shape[:2]}), got {R.shape}")
    if not np.allclose(P.sum(axis=2), 1.0):
        raise ValueError("each P[s, a, :] must sum to 1")
    S = P.shape[0]
    terminal = np.zeros(S, dtype=bool) if terminal is None else np.asarray(terminal, dtype=bool)
    if terminal.shape != (S,):
        raise ValueError(f"terminal must have shape ({S},), got {terminal.shape}")
    return P, R, terminal


def _q_from_v(P, R, gamma, V, terminal):
    V = np.where(terminal, 0.0, V)
    return np.einsum("sat,sat->sa", P, R + gamma * V[None, None, :])


class ValueIterationResult(NamedTuple):
    values: np.ndarray      # V*(s), 0 at terminal states
    policy: np.ndarray      # a greedy action per state (ties -> lowest action index)
    iterations: int         # sweeps until the largest change was <= tol


def value_iteration(P, R, gamma, terminal=None, tol=1e-10, max_iter=10_000, V0=None):
    """Value iteration from ``V = 0`` (or ``V0``) until a sweep changes no value by more than ``tol``.

    ``P[s, a, s']`` are transition probabilities, ``R[s, a, s']`` (or ``R[s, a]``) rewards and
    ``terminal`` a boolean mask of terminal states, whose value is held at 0. Returns
    ``(values, policy, iterations)``; ``iterations`` counts the sweeps, including the last one
    that found nothing left to change. Raises RuntimeError after ``max_iter`` sweeps.
    """
    P, R, terminal = _check_model(P, R, terminal)
    V = np.zeros(P.shape[0]) if V0 is None else np.where(terminal, 0.0, np.asarray(V0, dtype=float))
    for sweep in range(1, max_iter + 1):
        Q = _q_from_v(P, R, gamma, V, terminal)
        V_new = np.where(terminal, 0.0, Q.max(axis=1))
        change = np.max(np.abs(V_new - V))
        V = V_new
        if change <= tol:
            return ValueIterationResult(V, Q.argmax(axis=1), sweep)
    raise RuntimeError(f"value iteration did not converge in {max_iter} sweeps (last change {change:.3g})")


def policy_evaluation(P, R, gamma, policy, terminal=None):
    """Exact ``V^pi`` and ``Q^pi`` of a tabular policy.

    ``policy`` is either an array (S,) of actions (deterministic) or an array (S, A) of action
    probabilities. Solves ``V = r_pi + gamma P_pi V`` on the non-terminal states (V = 0 at
    terminal ones), then ``Q[s, a] = sum_s' P[s, a, s'] (R[s, a, s'] + gamma V[s'])``.
    Returns ``(V, Q)``. With ``gamma = 1`` the policy must reach a terminal state with
    probability 1 from everywhere, otherwise the system is singular and a ValueError is raised.
    """
    P, R, terminal = _check_model(P, R, terminal)
    S, A, _ = P.shape
    policy = np.asarray(policy)
    if policy.shape == (S,):
        pi = np.zeros((S, A))
        pi[np.arange(S), policy.astype(int)] = 1.0
    elif policy.shape == (S, A):
        pi = policy.astype(float)
    else:
        raise ValueError(f"policy must have shape ({S},) or ({S}, {A}), got {policy.shape}")
    P_pi = np.einsum("sa,sat->st", pi, P)               # state-to-state transitions under pi
    r_pi = np.einsum("sa,sat,sat->s", pi, P, R)         # expected one-step reward under pi
    live = ~terminal
    M = np.eye(live.sum()) - gamma * P_pi[np.ix_(live, live)]
    V = np.zeros(S)
    try:
        V[live] = np.linalg.solve(M, r_pi[live])
    except np.linalg.LinAlgError:
        raise ValueError("V^pi is not defined: with this gamma the policy never stops collecting "
                         "(use gamma < 1 or a policy that reaches a terminal state)") from None
    if not np.all(np.isfinite(V)) or np.linalg.cond(M) > 1e12:
        raise ValueError("V^pi is not defined: with this gamma the policy never stops collecting "
                         "(use gamma < 1 or a policy that reaches a terminal state)")
    return V, _q_from_v(P, R, gamma, V, terminal)


# ---------------------------------------------------------------------------------------------
# A small learner for the chain
# ---------------------------------------------------------------------------------------------
def greedy_reaches_goal(theta, m, n):
    """Whether the greedy policy of ``theta`` walks straight from 0 to n (right in states 0..n-1).

    That is what optimal means on the chain for any gamma < 1, judged from the start state.
    """
    theta = np.asarray(theta)
    path = np.arange(m, m + n)  # observation indices of states 0, 1, ..., n-1
    return bool(np.all(theta[path, 1] > theta[path, 0]))


def _p_right(theta, s):
    """pi(right|s) = sigmoid(theta[s, 1] - theta[s, 0]) for a softmax over two actions."""
    x = min(max(float(theta[s, 0] - theta[s, 1]), -50.0), 50.0)  # clipped: exp must not overflow
    return 1.0 / (1.0 + math.exp(x))


def chain_reinforce(env, total_steps, lr=0.5, gamma=0.99, seed=0, stop_when_solved=False):
    """Tabular softmax REINFORCE on the chain (``pgcourse/Chain-v0``, possibly wrapped).

    The policy is ``pi_theta(a|s) = softmax(theta[s])_a`` with ``theta`` of shape (S, 2), started
    at 0 (uniform). After each episode every visited ``theta[s_t]`` moves by
    ``lr * G^gamma_t * (onehot(a_t) - pi_theta(.|s_t))``, where ``G^gamma_t`` is the discounted reward-to-go of
    the rewards *the environment returns* (shaped ones if it is wrapped). Whether an episode
    succeeded is read from ``info["position"]``, so shaping cannot fake it.

    Returns ``(theta, history)``: ``history`` (a :class:`pgcourse.history.History` table) has one
    row per finished episode with ``iteration``, ``step`` (environment steps so far), ``length``,
    ``success`` (the episode reached n), ``greedy_optimal`` (after the update, the greedy policy
    walks from 0 straight to n) and ``wall_time``. With
    ``stop_when_solved=True`` training stops early, once some episode has succeeded and the
    greedy policy is optimal (what :func:`steps_until` needs), instead of using all
    ``total_steps``.
    """
    chain = env.unwrapped
    m, n = chain.m, chain.n
    rng = np.random.default_rng(seed)
    theta = np.zeros((chain.n_states, 2))
    obs, info = env.reset(seed=seed)
    history, step, solved_once = History(total_steps, progress_bar=False), 0, False
    while not history.done():
        states, actions, rewards = [], [], []
        done = False
        while not done:
            s = int(obs)
            a = int(rng.random() < _p_right(theta, s))
            obs, r, terminated, truncated, info = env.step(a)
            states.append(s)
            actions.append(a)
            rewards.append(float(r))
            step += 1
            done = terminated or truncated
        success = bool(terminated and info["position"] == n)
        G = reward_to_go(np.array(rewards), gamma)
        # Score of a softmax over two actions: onehot(a) - pi(.|s). Accumulate, then apply, so
        # the whole episode is scored under the policy that generated it.
        grad = np.zeros_like(theta)
        for s, a, G_t in zip(states, actions, G):
            score = a - _p_right(theta, s)
            grad[s, 1] += G_t * score
            grad[s, 0] -= G_t * score
        theta += lr * grad
        optimal = greedy_reaches_goal(theta, m, n)
        history.log({"step": step, "length": len(rewards), "success": success, "greedy_optimal": optimal})
        solved_once = solved_once or success
        if stop_when_solved and solved_once and optimal:
            break
        obs, info = env.reset()
    return theta, history.table()


def steps_until(history, column):
    """Environment steps until the first episode where ``history[column]`` is true (NaN if never)."""
    hits = history.loc[history[column].astype(bool), "step"]
    return float(hits.iloc[0]) if len(hits) else float("nan")
