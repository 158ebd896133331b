r"""Returns, TD residuals and advantage estimates, written as the book writes them.

Every estimator here is one backward pass over time. For a stream of rewards
$r_0, \dots, r_{T-1}$ with episode-end flags $d_t$ (1 where an episode ended at step $t$):

    reward-to-go         G^gamma_t = r_t + gamma * (1 - d_t) * G^gamma_{t+1},      G^gamma_T = 0
                         (the book's G_t when gamma = 1, its G^gamma_t otherwise)
    TD residual          delta_t = r_t + gamma * V(s_{t+1}) - V(s_t)
    GAE(gamma, lam)      A_t     = delta_t + gamma * lam * (1 - d_t) * A_{t+1},    A_T = 0
    n-step return        G_t^(n) = sum_{k<n} gamma^k r_{t+k} + gamma^n V(s_{t+n})

Conventions shared by all functions:

* Arrays are time-major: shape ``(T,)`` for one stream or ``(T, N)`` for ``N`` parallel
  environments. Every array argument must have the shape of ``rewards``.
* ``values[t]`` is $V(s_t)$ and ``next_values[t]`` is $V(s_{t+1})$, which the caller has
  already set to 0 where $s_{t+1}$ is terminal and to V(final observation) where the episode
  was truncated by a time limit. That is the only place where terminated and truncated differ.
* ``episode_ends[t]`` is true where an episode ended at step ``t`` (terminated or truncated);
  ``None`` means one unbroken segment. Sums never cross an episode end. The end of the data
  is treated like an episode end: the last segment bootstraps from ``next_values`` of its
  last step (reward-to-go, which has no values, simply stops there).
* numpy in, numpy out; torch in, torch out (the type of ``rewards``, or of ``x`` for
  :func:`normalize`). The results are *targets*, constants in any loss: torch inputs are
  detached, the recursion runs in float64 numpy, and the result is a new tensor with the
  input's floating dtype and device. No gradient flows through these functions.
* Bad shapes or values raise ``ValueError`` naming the offending argument.
"""

from __future__ import annotations

import numbers

import numpy as np
import torch

__all__ = [
    "discounted_return",
    "trajectory_returns",
    "reward_to_go",
    "monte_carlo_advantages",
    "td_residuals",
    "n_step_returns",
    "gae",
    "normalize",
]


# ------------------------------------------------------------- checks and conversions


def _is_tensor(x) -> bool:
    return isinstance(x, torch.Tensor)


def _as_float_array(x, name: str) -> np.ndarray:
    """``x`` as a float64 numpy array (detached copy for torch tensors)."""
    if _is_tensor(x):
        x = x.detach().to("cpu", torch.float64).numpy()
    try:
        arr = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name} must be a numeric array, got {type(x).__name__}") from err
    return arr


def _check_stream(x, name: str) -> np.ndarray:
    """A time-major array of shape (T,) or (T, N)."""
    arr = _as_float_array(x, name)
    if arr.ndim not in (1, 2):
        raise ValueError(
            f"{name} must have shape (T,) or (T, N) (time-major), got shape {arr.shape}"
        )
    return arr


def _check_like(x, name: str, shape: tuple) -> np.ndarray:
    """An array with the same shape as ``rewards``."""
    arr = _as_float_array(x, name)
    if arr.shape != shape:
        raise ValueError(f"{name} must have the shape of rewards {shape}, got {arr.shape}")
    return arr


def _check_ends(episode_ends, shape: tuple) -> np.ndarray:
    """Episode-end flags as a float array of 0s and 1s (all 0 when ``None``)."""
    if episode_ends is None:
        return np.zeros(shape)
    ends = _check_like(episode_ends, "episode_ends", shape)
    if not np.all((ends == 0) | (ends == 1)):
        raise ValueError("episode_ends must contain only booleans (or 0/1)")
    return ends


def _check_unit(x, name: str) -> float:
    """A discount-like scalar in [0, 1]."""
    if _is_tensor(x) or isinstance(x, np.ndarray):
        x = x.item() if x.ndim == 0 else x  # accept 0-d arrays and tensors
    if isinstance(x, bool) or not isinstance(x, numbers.Real):
        raise ValueError(f"{name} must be a number in [0, 1], got {x!r}")
    x = float(x)
    if not 0.0 <= x <= 1.0:  # also rejects NaN
        raise ValueError(f"{name} must be in [0, 1], got {x}")
    return x


def _like(result: np.ndarray, reference):
    """Return ``result`` with the array type (and dtype/device) of ``reference``."""
    if _is_tensor(reference):
        dtype = reference.dtype if reference.is_floating_point() else torch.get_default_dtype()
        return torch.as_tensor(result, dtype=dtype, device=reference.device)
    ref_dtype = np.asarray(reference).dtype
    dtype = ref_dtype if np.issubdtype(ref_dtype, np.floating) else np.float64
    return result.astype(dtype, copy=False)


def _backward_recursion(x: np.ndarray, decay: np.ndarray) -> np.ndarray:
    """y_t = x_t + decay_t * y_{t+1} for t = T-1, ..., 0, with y_T = 0.

    The one loop every estimator below is made of. It runs over time only; each step is
    vectorised over the N parallel environments.
    """
    y = np.empty_like(x)
    next_y = 0.0
    for t in reversed(range(len(x))):
        next_y = x[t] + decay[t] * next_y
        y[t] = next_y
    return y


# --------------------------------------------------------------------------- estimators


def discounted_return(rewards, gamma) -> float:
    r"""Discounted return of one episode, $G^\gamma_0 = \sum_{t=0}^{T-1} \gamma^t r_t$.

    ``rewards`` has shape ``(T,)``; the result is a Python float.
    """
    r = _as_float_array(rewards, "rewards")
    if r.ndim != 1:
        raise ValueError(f"rewards must have shape (T,) (one episode), got shape {r.shape}")
    gamma = _check_unit(gamma, "gamma")
    return float(np.sum(gamma ** np.arange(len(r)) * r))


def trajectory_returns(rewards, episode_ends=None):
    r"""The whole return $R(\tau) = \sum_t r_t$ of the episode containing each step, shape of ``rewards``.

    Book: Chapter 3, Algorithm 1 (the weight $\psi_t = R(\tau)$ of every step of $\tau$).

    Undiscounted and without bootstrapping, as Algorithm 1 is for whole episodes: it is the
    reward-to-go $G_0$ of the episode's first step, carried forward to all its steps.
    """
    r = _check_stream(rewards, "rewards")
    ends = _check_ends(episode_ends, r.shape)
    G = _backward_recursion(r, 1.0 - ends)  # undiscounted reward-to-go within each episode
    R = G.copy()
    for t in range(1, len(r)):  # a step that does not start an episode has the return of its predecessor
        R[t] = np.where(ends[t - 1] == 1.0, G[t], R[t - 1])
    return _like(R, rewards)


def reward_to_go(rewards, gamma=1.0, episode_ends=None):
    r"""Reward-to-go $G^\gamma_t = \sum_{t'=t}^{e_t} \gamma^{t'-t} r_{t'}$ of every step ($G_t$ if $\gamma = 1$).

    Book: Chapter 3, Algorithm 2 ($\gamma = 1$, $\psi_t = G_t$) and Algorithm 3 ($\gamma < 1$,
    $\psi_t = G^\gamma_t$).

    $e_t$ is the last step of the episode containing $t$ (or the last step of the data).
    Computed by the backward recursion $G^\gamma_t = r_t + \gamma (1 - d_t) G^\gamma_{t+1}$,
    $G^\gamma_T = 0$.
    No bootstrapping: an episode cut off by the end of the data just stops there.
    """
    r = _check_stream(rewards, "rewards")
    gamma = _check_unit(gamma, "gamma")
    ends = _check_ends(episode_ends, r.shape)

    G = _backward_recursion(r, gamma * (1.0 - ends))  # G^gamma_t = r_t + gamma (1 - d_t) G^gamma_{t+1}
    return _like(G, rewards)


def td_residuals(rewards, values, next_values, gamma):
    r"""TD residuals $\delta_t = r_t + \gamma V(s_{t+1}) - V(s_t)$.

    Book: Chapter 5, section ac-mc-vs-bootstrap; Chapter 6, section gae-telescoping.

    ``values[t]`` $= V(s_t)$, ``next_values[t]`` $= V(s_{t+1})$ (0 after a terminal state).
    """
    r = _check_stream(rewards, "rewards")
    v = _check_like(values, "values", r.shape)
    next_v = _check_like(next_values, "next_values", r.shape)
    gamma = _check_unit(gamma, "gamma")
    return _like(r + gamma * next_v - v, rewards)


def _bootstrapped_returns(r, next_v, gamma, ends):
    """H_t, the discounted return from t to the end of its segment plus the bootstrap there.

    The end of the data counts as a segment end too (d_{T-1} = 1):
    H_t = r_t + gamma [(1 - d_t) H_{t+1} + d_t next_values_t]. Returns (H, segment-end flags).
    """
    seg_end = ends.copy()
    if len(seg_end):
        seg_end[-1] = 1.0
    H = _backward_recursion(r + gamma * seg_end * next_v, gamma * (1.0 - seg_end))
    return H, seg_end


def monte_carlo_advantages(rewards, values, next_values, gamma, episode_ends=None):
    r"""$\hat A_t = G^\gamma_t - V(s_t)$ with the Monte Carlo return $G^\gamma_t$ of the rest of the episode.

    Book: Chapter 4, Algorithm 5 (the fitted state-value baseline, $\psi_t = G_t - V_\phi(s_t)$,
    here with a discount: $G_t$ is $G^\gamma_t$ at $\gamma = 1$).
    $G^\gamma_t = r_t + \gamma G^\gamma_{t+1}$ inside an episode; at its last step the tail is ``next_values``,
    which is 0 after a termination (plain reward-to-go) and V(final observation) after a
    time-limit truncation: that value stands in for the rewards the time limit cut off, the
    package's one rule for truncations. The value targets are ``advantages + values`` ($G^\gamma_t$).
    """
    r = _check_stream(rewards, "rewards")
    v = _check_like(values, "values", r.shape)
    next_v = _check_like(next_values, "next_values", r.shape)
    gamma = _check_unit(gamma, "gamma")
    ends = _check_ends(episode_ends, r.shape)
    G, _ = _bootstrapped_returns(r, next_v, gamma, ends)
    return _like(G - v, rewards)


def n_step_returns(rewards, next_values, gamma, n, episode_ends=None):
    r"""n-step returns $G_t^{(n)} = \sum_{k=0}^{n-1} \gamma^k r_{t+k} + \gamma^n V(s_{t+n})$.

    Book: Chapter 5, section ac-n-step.

    If the episode (or the data) ends after $m < n$ steps, at step $t+m-1$, the sum stops
    there and bootstraps from that step: $\sum_{k<m} \gamma^k r_{t+k} + \gamma^m$
    ``next_values[t+m-1]`` (0 if the episode terminated, V(final obs) if truncated).

    Computed in O(T): with $H_t$ the discounted return of step $t$ to the end of its segment
    plus the bootstrap there (a backward recursion), an n-step return is $H_t$ with its
    tail after $n$ steps swapped for the value estimate:
    $G_t^{(n)} = H_t - \gamma^n H_{t+n} + \gamma^n V(s_{t+n})$ if the segment of $t$ lasts
    more than $n$ steps, and $G_t^{(n)} = H_t$ otherwise.
    """
    r = _check_stream(rewards, "rewards")
    next_v = _check_like(next_values, "next_values", r.shape)
    gamma = _check_unit(gamma, "gamma")
    if isinstance(n, bool) or not isinstance(n, numbers.Integral) or n < 1:
        raise ValueError(f"n must be an integer >= 1, got {n!r}")
    ends = _check_ends(episode_ends, r.shape)
    T = len(r)
    if T == 0:
        return _like(r.copy(), rewards)

    # Count the end of the data as a segment end too (d_{T-1} = 1), then
    #   H_t = r_t + gamma [(1 - d_t) H_{t+1} + d_t V(s_{t+1})]   return to the segment end
    #   m_t = 1 + (1 - d_t) m_{t+1}                             steps to the segment end
    H, seg_end = _bootstrapped_returns(r, next_v, gamma, ends)
    steps_left = _backward_recursion(np.ones_like(r), 1.0 - seg_end)

    G = H.copy()
    if n < T:
        tail_swap = gamma**n * (next_v[n - 1 : T - 1] - H[n:])
        G[: T - n] += np.where(steps_left[: T - n] > n, tail_swap, 0.0)
    return _like(G, rewards)


def gae(rewards, values, next_values, gamma, lam, episode_ends=None):
    r"""Generalized advantage estimates $\hat A_t = \sum_{l \ge 0} (\gamma\lambda)^l \delta_{t+l}$.

    Book: Chapter 6, section gae-definition (and section gae-average: the exponentially weighted
    average of the n-step advantages).

    The sum stops at the end of the episode containing $t$ (and at the end of the data).
    Computed by the backward recursion
    $\hat A_t = \delta_t + \gamma \lambda (1 - d_t) \hat A_{t+1}$, $\hat A_T = 0$.
    $\lambda = 0$ gives the TD residuals; $\lambda = 1$ gives the Monte-Carlo return with a
    bootstrapped tail minus $V(s_t)$ (the sum telescopes when ``next_values[t]`` equals
    ``values[t+1]`` inside an episode, as it does for one critic). The value targets of GAE
    are ``advantages + values``.
    """
    r = _check_stream(rewards, "rewards")
    v = _check_like(values, "values", r.shape)
    next_v = _check_like(next_values, "next_values", r.shape)
    gamma = _check_unit(gamma, "gamma")
    lam = _check_unit(lam, "lam")
    ends = _check_ends(episode_ends, r.shape)

    delta = r + gamma * next_v - v
    # A_t = delta_t + gamma lam (1 - d_t) A_{t+1}: the factor is 0 across an episode end
    A = _backward_recursion(delta, gamma * lam * (1.0 - ends))
    return _like(A, rewards)


def normalize(x, eps=1e-8, ddof=0):
    r"""Standardise over all elements: $(x - \bar x) / (\operatorname{std}(x) + \epsilon)$.

    Book: Chapter 4, Algorithm 4 (returns standardised over the batch); the algorithms also use it
    to standardise advantages.

    ``std`` is ``sqrt(sum_i (x_i - x_bar)^2 / (n - ddof))`` over the n elements: by default the
    population standard deviation (``ddof=0``, numpy's default); ``ddof=1`` gives the sample
    standard deviation (torch's ``Tensor.std()``), with which PPO standardises a minibatch's
    advantages as SB3 and CleanRL do.  ``ddof`` is an integer with ``0 <= ddof < n``.  Any shape
    is accepted.
    """
    arr = _as_float_array(x, "x")
    if arr.size == 0:
        raise ValueError("x must have at least one element")
    if not eps >= 0:
        raise ValueError(f"eps must be >= 0, got {eps!r}")
    if isinstance(ddof, bool) or not isinstance(ddof, (int, np.integer)) or not 0 <= ddof < arr.size:
        raise ValueError(f"ddof must be an integer with 0 <= ddof < {arr.size} (the number of elements), "
                         f"got {ddof!r}")
    return _like((arr - arr.mean()) / (arr.std(ddof=ddof) + eps), x)
