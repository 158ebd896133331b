r"""A point mass on a line, pushed by a force: a differentiable environment with a known optimum.

The state is s = (x, v), position and velocity; the action a is a force. With the time step
``DT`` = 0.1, the dynamics are linear with Gaussian noise and the reward is quadratic:

    s_{t+1} = f(s_t, a_t) + zeta_t,   f(s, a) = A s + B u,   zeta_t ~ N(0, SIGMA_ZETA^2 I),
    u = 2 clip(a, -1, 1)   (the force: the action space is the normalised [-1, 1]),
    A = [[1, DT], [0, 1]],   B = [[0], [DT]],
    r(s, a) = -(x^2 + 0.1 v^2 + u^2).

Episodes start at x_0 ~ U(-1, 1), v_0 ~ U(-0.5, 0.5), never terminate and are truncated after
``HORIZON`` = 100 steps (the time limit of ``gymnasium.make``); the return is the undiscounted sum
of the 100 rewards.

Why this environment: its dynamics and reward are written twice, once in numpy for gymnasium
and once as the torch function :func:`model_step` of (state, action, noise), so a whole
rollout can be differentiated with respect to the policy's parameters (SVG(inf), Chapter 9),
and the best possible policy is known in closed form: a linear-quadratic regulator (LQR).
:func:`lqr` solves the Riccati recursion backwards over the horizon and gives the exact optimal
expected return, against which a learned policy is measured. Without the clip the problem is
exactly linear-quadratic; with it, the optimal controller never reaches the bound from these
start states (its largest action is about 0.83), so the LQR optimum is the optimum of the
environment as well, up to the rare noise excursions.
"""

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces

DT = 0.1
MAX_FORCE = 2.0  # u = MAX_FORCE * a
SIGMA_ZETA = 0.02
HORIZON = 100
OBS_BOUND = 1000.0  # a finite box for the observation space (the env checker asks for one)
Q_DIAG = (1.0, 0.1)  # reward weights of x^2 and v^2
R_WEIGHT = 1.0  # reward weight of a^2
START_HIGH = (1.0, 0.5)  # x_0 ~ U(-1, 1), v_0 ~ U(-0.5, 0.5)

A = np.array([[1.0, DT], [0.0, 1.0]])
B = np.array([[0.0], [DT]])


def model_step(state, action, noise=None):
    """The environment as a torch function: ``(next_state, reward)`` for batches of states (..., 2)
    and actions (..., 1); ``noise`` (..., 2) is zeta_t (None: zero).  Differentiable in all three.

    >>> s1, r = model_step(s, policy(s), zeta)  # one step of a rollout that autograd can follow
    """
    force = MAX_FORCE * action.clamp(-1.0, 1.0)[..., 0]
    x, v = state[..., 0], state[..., 1]
    reward = -(Q_DIAG[0] * x**2 + Q_DIAG[1] * v**2 + R_WEIGHT * force**2)
    next_state = torch.stack([x + DT * v, v + DT * force], dim=-1)
    if noise is not None:
        next_state = next_state + noise
    return next_state, reward


def infer_noise(state, action, next_state):
    """zeta_t = s_{t+1} - f(s_t, a_t): the dynamics noise of a real transition (torch or numpy)."""
    state, action, next_state = (torch.as_tensor(np.asarray(x), dtype=torch.float64) if not isinstance(x, torch.Tensor)
                                 else x for x in (state, action, next_state))
    predicted, _ = model_step(state, action)
    return next_state - predicted


def lqr(horizon=HORIZON, dynamics=A, force_scale=MAX_FORCE):
    """The optimal time-varying controller a_t = -K_t s_t and its expected return.

    In terms of the action a (force u = 2a) the input matrix is 2B and the action cost 4.
    ``dynamics`` (the matrix A) and ``force_scale`` (u = force_scale a, in the dynamics and in the
    cost) describe another model of the same linear-quadratic form, for the optimal gains of the
    wrong models of Chapter 9; the defaults are the environment.
    Backwards from P_T = 0:  K_t = (R + B^T P_{t+1} B)^{-1} B^T P_{t+1} A,
    P_t = Q + A^T P_{t+1} (A - B K_t), with the cost-to-go E[s^T P_t s] + c_t, c_t = c_{t+1} +
    SIGMA_ZETA^2 tr(P_{t+1}).  Returns ``(gains, optimal_return)``: gains of shape (horizon, 1, 2)
    and -E[s_0^T P_0 s_0] - c_0 for the uniform start distribution, E[s_0 s_0^T] = diag(high^2/3).
    """
    Q, R = np.diag(Q_DIAG), np.array([[R_WEIGHT * force_scale**2]])
    Bu, Am = force_scale * B, np.asarray(dynamics, dtype=float)
    P, c = np.zeros((2, 2)), 0.0
    gains = []
    for _ in range(horizon):
        c += SIGMA_ZETA**2 * np.trace(P)
        K = np.linalg.solve(R + Bu.T @ P @ Bu, Bu.T @ P @ Am)
        P = Q + Am.T @ P @ (Am - Bu @ K)
        gains.append(K)
    second_moment = np.diag(np.square(START_HIGH) / 3.0)
    return np.array(gains[::-1]), -float(np.trace(P @ second_moment) + c)


def fixed_gain_return(gain, horizon=HORIZON):
    """Exact expected return of the stationary controller a = -gain s on the unclipped dynamics.

    The second moment S_t = E[s_t s_t^T] follows S_{t+1} = (A - 2B K) S_t (A - 2B K)^T + SIGMA_ZETA^2 I
    from S_0 = diag(high^2/3), and the expected reward of step t is -tr((Q + 4 K^T K) S_t).  With
    the gain of :func:`lqr` at t = 0 this is the return of :func:`lqr_policy` up to the clip, to
    compare with the time-varying optimum.
    """
    K = np.asarray(gain, dtype=float).reshape(1, 2)
    closed_loop = A - MAX_FORCE * B @ K
    cost = np.diag(Q_DIAG) + R_WEIGHT * MAX_FORCE**2 * K.T @ K
    S, total = np.diag(np.square(START_HIGH) / 3.0), 0.0
    for _ in range(horizon):
        total -= np.trace(cost @ S)
        S = closed_loop @ S @ closed_loop.T + SIGMA_ZETA**2 * np.eye(2)
    return float(total)


def lqr_policy():
    """The stationary LQR controller a = -K s (K the gain at the start of the horizon) as a torch
    function of observations, to evaluate next to a learned policy on the same episodes; it differs
    from the time-varying optimum only in the last steps, where K_t shrinks to 0."""
    gain = torch.as_tensor(lqr()[0][0].T, dtype=torch.float32)  # (2, 1)

    def policy(obs):
        return -torch.as_tensor(obs, dtype=torch.float32) @ gain

    return policy


class PointMassEnv(gym.Env):
    """The point mass of the module docstring as a gymnasium environment.

    Actions outside [-1, 1] are clipped; ``info["noise"]`` is the noise zeta_t of the step, which
    a learner could also recover from the transition with :func:`infer_noise`.
    """

    metadata = {"render_modes": []}
    model_step = staticmethod(model_step)  # the same dynamics and reward as a torch function

    def __init__(self):
        # |a| <= 1 keeps |v| <= 20.5 and |x| <= 107 within 100 steps: the bounds are never met
        self.observation_space = spaces.Box(-OBS_BOUND, OBS_BOUND, shape=(2,), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self.state = None

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        high = np.array(START_HIGH)
        self.state = self.np_random.uniform(-high, high)
        return self.state.astype(np.float32), {}

    def step(self, action):
        force = MAX_FORCE * float(np.clip(np.asarray(action, dtype=np.float64).reshape(-1)[0], -1.0, 1.0))
        x, v = self.state
        reward = -(Q_DIAG[0] * x**2 + Q_DIAG[1] * v**2 + R_WEIGHT * force**2)
        noise = self.np_random.normal(0.0, SIGMA_ZETA, size=2)
        self.state = A @ self.state + B[:, 0] * force + noise
        return self.state.astype(np.float32), float(reward), False, False, {"noise": noise}
