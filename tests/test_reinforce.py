"""pgcourse.algos.reinforce: the three choices of psi, the surrogate, learning, continuous actions."""

import numpy as np
import pytest
import torch

from pgcourse import algos, baselines
from pgcourse.algos import reinforce
from pgcourse.policies import CategoricalMLP, GaussianMLP

# Two episodes, [1, 2, 3] and [4, 5], in one time-major stream.
REWARDS = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
ENDS = np.array([False, False, True, False, True])


@pytest.mark.parametrize(
    "estimator, expected",
    [
        ("return", [6.0, 6.0, 6.0, 9.0, 9.0]),  # Algorithm 1: R(tau) at every step
        ("reward_to_go", [6.0, 5.0, 3.0, 9.0, 5.0]),  # Algorithm 2: G_t
        ("discounted", [1 + 0.5 * 2 + 0.25 * 3, 2 + 0.5 * 3, 3.0, 4 + 0.5 * 5, 5.0]),  # gamma = 0.5
    ],
)
def test_psi_on_a_hand_example(estimator, expected):
    psi = reinforce.compute_psi(REWARDS, ENDS, estimator, gamma=0.5)
    np.testing.assert_allclose(psi, expected)


def test_unknown_estimator_is_rejected():
    with pytest.raises(ValueError, match="estimator"):
        reinforce.compute_psi(REWARDS, ENDS, "advantage")
    with pytest.raises(ValueError, match="estimator"):
        reinforce.train("CartPole-v1", reinforce.Config(estimator="total"))


def test_surrogate_gradient_is_the_policy_gradient_estimate():
    """grad of -L(theta) is -(1/N) sum_t grad log pi(a_t|s_t) psi_t."""
    torch.manual_seed(0)
    policy = CategoricalMLP(4, 2, hidden=(8,))
    obs, actions = torch.randn(5, 4), torch.tensor([0, 1, 1, 0, 1])
    psi = reinforce.compute_psi(REWARDS, ENDS, "reward_to_go")
    loss = reinforce.surrogate_loss(policy(obs).log_prob(actions), torch.as_tensor(psi).float())
    policy.zero_grad()
    loss.backward()
    grad = torch.cat([p.grad.reshape(-1) for p in policy.parameters()])
    scores = baselines.step_scores(policy, obs, actions)
    expected = -(scores * torch.as_tensor(psi).float()[:, None]).mean(0)
    torch.testing.assert_close(grad, expected)


# 20k steps take REINFORCE (defaults, Algorithm 2) on CartPole-v1 from a mean return of about
# 25 (18-28) in its first three batches to 68-138 in its last three, on seeds 0-19.
@pytest.mark.parametrize("seed", [0, 1])
def test_reinforce_improves_cartpole(seed):
    _, history = reinforce.train("CartPole-v1", reinforce.Config(total_steps=20_000), seed=seed)
    first, last = history["mean_return"].iloc[:3].mean(), history["mean_return"].iloc[-3:].mean()
    assert history["step"].iloc[-1] >= 20_000
    assert last > 50 and last > 2 * first, f"mean return {first:.1f} -> {last:.1f}"


def test_history_columns_and_determinism():
    config = reinforce.Config(total_steps=3_000, estimator="return", eval_every_steps=500, eval_episodes=4)
    _, h1 = reinforce.train("CartPole-v1", config, seed=5)
    _, h2 = reinforce.train("CartPole-v1", config, seed=5)
    for column in ("step", "mean_return", "wall_time", "loss", "entropy", "eval_return"):
        assert column in h1.columns
    assert h1["step"].is_monotonic_increasing
    assert np.isnan(h1["eval_return"].iloc[0]) and not np.isnan(h1["eval_return"].iloc[1])
    np.testing.assert_array_equal(h1["mean_return"], h2["mean_return"])


def test_continuous_actions_on_pendulum():
    config = reinforce.Config(total_steps=1_600, episodes_per_batch=2, num_envs=2, normalize=True)
    policy, history = reinforce.train("Pendulum-v1", config, seed=0)
    assert isinstance(policy, GaussianMLP)
    assert len(history) == 4  # 4 batches of 2 episodes of 200 steps
    assert np.isfinite(history[["loss", "entropy", "mean_return"]].to_numpy()).all()
    dist = policy(torch.zeros(7, 3))
    assert dist.sample().shape == (7, 1) and dist.log_prob(dist.sample()).shape == (7,)


def test_registered_for_the_command_line():
    assert algos.get("reinforce") is reinforce
