"""The differentiable point mass: a real gymnasium env, and a torch model that matches it."""

import warnings

import gymnasium as gym
import numpy as np
import torch
from gymnasium.utils.env_checker import check_env

import pgcourse  # noqa: F401  (registers the ids)
from pgcourse.envs import pointmass as pm

ENV_ID = "pgcourse/PointMass-v0"


def test_registered_and_passes_the_env_checker():
    env = gym.make(ENV_ID)
    assert env.spec.max_episode_steps == pm.HORIZON
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)


def test_torch_model_reproduces_the_env_with_the_inferred_noise():
    env = gym.make(ENV_ID)
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(pm.HORIZON):
        action = rng.uniform(-1.5, 1.5, size=1).astype(np.float32)  # beyond the bounds too: clipping
        next_obs, reward, terminated, truncated, info = env.step(action)
        zeta = pm.infer_noise(obs, action, next_obs)
        assert np.allclose(zeta.numpy(), info["noise"], atol=1e-5)
        s1, r = pm.model_step(torch.tensor(obs, dtype=torch.float64), torch.tensor(action, dtype=torch.float64), zeta)
        assert np.allclose(s1.numpy(), next_obs, atol=1e-6)
        assert np.isclose(r.item(), reward, rtol=1e-5, atol=1e-5)
        assert not terminated
        obs = next_obs
    assert truncated  # a time limit, never a terminal state


def test_rollout_gradient_matches_finite_differences():
    """d/dtheta of a 30-step return of a linear policy, by autograd and by central differences."""
    gen = torch.Generator().manual_seed(0)
    s0 = torch.rand(8, 2, generator=gen, dtype=torch.float64) - 0.5
    noise = 0.02 * torch.randn(30, 8, 2, generator=gen, dtype=torch.float64)

    def total_return(theta):
        s, total = s0, 0.0
        for t in range(30):
            a = (s @ theta)[..., None]
            s, r = pm.model_step(s, a, noise[t])
            total = total + r.sum()
        return total

    theta = torch.tensor([-0.4, -0.6], dtype=torch.float64, requires_grad=True)
    (grad,) = torch.autograd.grad(total_return(theta), theta)
    eps = 1e-6
    fd = torch.stack([(total_return(theta.detach() + eps * e) - total_return(theta.detach() - eps * e)) / (2 * eps)
                      for e in torch.eye(2, dtype=torch.float64)])
    assert torch.allclose(grad, fd, rtol=1e-6, atol=1e-8)
    assert grad.abs().min() > 1e-3  # a real gradient, not a zero from a clipped action


def test_lqr_return_is_the_mean_return_of_the_lqr_controller():
    gains, optimal = pm.lqr()
    env = gym.make(ENV_ID)
    returns = []
    for episode in range(400):
        env.reset(seed=episode)
        total, t, done = 0.0, 0, False
        while not done:
            a = -(gains[t] @ env.unwrapped.state)
            _, r, terminated, truncated, _ = env.step(a.astype(np.float32))
            total, t, done = total + r, t + 1, terminated or truncated
        returns.append(total)
    stderr = np.std(returns) / np.sqrt(len(returns))
    assert abs(np.mean(returns) - optimal) < 4 * stderr


def test_fixed_gain_return_is_the_mean_return_of_a_fixed_gain_in_the_model():
    """Exact second-moment recursion against 20,000 simulated episodes of the torch model."""
    gain = np.array([[0.8, 0.5]])  # a stationary gain other than the optimum, actions well inside +-1
    n = 20_000
    gen = torch.Generator().manual_seed(0)
    state = (2 * torch.rand(n, 2, generator=gen, dtype=torch.float64) - 1) * torch.tensor(pm.START_HIGH, dtype=torch.float64)
    total = torch.zeros(n, dtype=torch.float64)
    for _ in range(pm.HORIZON):
        noise = pm.SIGMA_ZETA * torch.randn(n, 2, generator=gen, dtype=torch.float64)
        state, r = pm.model_step(state, -(state @ torch.tensor(gain.T)), noise)
        total += r
    stderr = total.std().item() / np.sqrt(n)
    assert abs(total.mean().item() - pm.fixed_gain_return(gain)) < 4 * stderr
    # the time-varying optimum is better than any fixed gain, the optimal K_0 included
    gains, optimal = pm.lqr()
    assert optimal > pm.fixed_gain_return(gains[0]) > pm.fixed_gain_return(gain)


def test_lqr_of_another_model():
    gains = pm.lqr()[0]
    # a quarter of the force in the dynamics and in the cost: the same problem in u, so K = 4 K_true
    assert np.allclose(pm.lqr(force_scale=0.25 * pm.MAX_FORCE)[0], 4 * gains)
    # without the drift, x cannot be moved: its optimal gain is 0, v is still damped
    no_drift = pm.lqr(dynamics=np.eye(2))[0]
    assert np.all(no_drift[:, 0, 0] == 0) and np.all(no_drift[:-1, 0, 1] > 0)
