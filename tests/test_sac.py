"""SAC's pieces: the squashed Gaussian's log-density, the soft target, the actor and temperature losses."""

import math
import types

import torch
from torch.distributions import AffineTransform, Normal, TanhTransform, TransformedDistribution

import pgcourse  # noqa: F401
from pgcourse.algos import sac


def test_squashed_log_prob_is_the_density_of_c_tanh_u():
    torch.manual_seed(0)  # float64: torch's reference inverts tanh, which float32 cannot do near +-1
    mean, log_std = torch.randn(64, 2, dtype=torch.float64), 0.5 * torch.randn(64, 2, dtype=torch.float64)
    u = mean + log_std.exp() * torch.randn(64, 2, dtype=torch.float64)
    reference = TransformedDistribution(Normal(mean, log_std.exp()), [TanhTransform(), AffineTransform(0.0, 2.0)])
    expected = reference.log_prob(2.0 * torch.tanh(u)).sum(-1)
    assert torch.allclose(sac.squashed_log_prob(u, mean, log_std, action_scale=2.0), expected, atol=1e-6)


def test_squashed_density_integrates_to_one():
    """The density of a = c tanh(u) on (-c, c), integrated by the trapezoid rule, is 1 (without
    the Jacobian it would be a density of u, not of a, and integrate to something else)."""
    c, mean, log_std = 2.0, torch.tensor([[0.7]]), torch.tensor([[0.3]])
    a = torch.linspace(-c, c, 200_001, dtype=torch.float64)[1:-1]
    u = torch.atanh(a / c).unsqueeze(-1)
    density = sac.squashed_log_prob(u, mean.double(), log_std.double(), c).exp()
    assert abs(torch.trapezoid(density, a).item() - 1.0) < 1e-3


def test_log1m_tanh_squared_is_stable_where_the_naive_form_is_not():
    u = torch.tensor([-30.0, -3.0, 0.0, 0.5, 12.0, 30.0])
    exact = torch.log1p(-torch.tanh(u.double()) ** 2)
    naive_finite = torch.isfinite(torch.log(1 - torch.tanh(u) ** 2))
    assert not naive_finite.all()  # float32 rounds 1 - tanh^2 to 0 at |u| = 30
    stable = sac.log1m_tanh_squared(u)
    assert torch.isfinite(stable).all()
    exact_big = 2 * (math.log(2) - 30.0)  # log(4 / (e^u + e^-u)^2) ~ 2 log 2 - 2|u|
    assert abs(stable[-1].item() - exact_big) < 1e-4 and abs(stable[0].item() - exact_big) < 1e-4
    assert torch.allclose(stable[1:5].double(), exact[1:5], atol=1e-5)


def test_sample_is_reparameterised_and_bounded():
    torch.manual_seed(0)
    actor = sac.SquashedGaussianMLP(3, 1, (16,), action_scale=2.0)
    obs, z = torch.randn(32, 3), torch.randn(32, 1)
    a, log_prob = actor.sample(obs, z)
    mean, log_std = actor.params(obs)
    assert torch.allclose(a, 2.0 * torch.tanh(mean + log_std.exp() * z))
    assert torch.allclose(log_prob, sac.squashed_log_prob(mean + log_std.exp() * z, mean, log_std, 2.0))
    assert a.abs().max() < 2.0 and a.requires_grad
    assert torch.allclose(actor(obs), 2.0 * torch.tanh(mean))  # the evaluated action


class FixedPolicy(torch.nn.Module):
    """sample(s) returns a = s_0 with log pi = s_1 (known values for the target)."""

    def sample(self, obs):
        return obs[:, :1], obs[:, 1]


class LinearTwin(torch.nn.Module):
    def forward(self, obs, action):
        return action[:, 0] + 1.0, 2.0 * action[:, 0]


def test_soft_target_subtracts_alpha_log_pi_from_the_minimum():
    batch = types.SimpleNamespace(next_obs=torch.tensor([[2.0, -1.0], [0.5, 0.5]]),
                                  rewards=torch.tensor([1.0, 1.0]), terminated=torch.tensor([0.0, 1.0]))
    y = sac.soft_targets(batch, FixedPolicy(), LinearTwin(), nu=0.5, gamma=0.9)
    # first: min(3, 4) - 0.5 * (-1) = 3.5; second: terminal
    assert torch.allclose(y, torch.tensor([1.0 + 0.9 * 3.5, 1.0]))
    assert not y.requires_grad


def test_actor_loss_is_alpha_log_pi_minus_the_smaller_q():
    torch.manual_seed(3)
    actor, critic = sac.SquashedGaussianMLP(3, 1, (16,), 2.0), LinearTwin()
    obs = torch.randn(8, 3)
    torch.manual_seed(7)
    loss, log_prob = sac.actor_loss(actor, critic, obs, nu=0.3)
    torch.manual_seed(7)
    a, lp = actor.sample(obs)
    assert torch.allclose(loss, (0.3 * lp - torch.min(a + 1.0, 2.0 * a)).mean())
    assert not log_prob.requires_grad


def test_temperature_rises_when_the_entropy_is_below_target_and_falls_above():
    log_temperature = torch.tensor(0.0, requires_grad=True)
    low_entropy = torch.full((10,), 2.0)  # -log pi = -2 < H_bar = -1
    sac.temperature_loss(log_temperature, low_entropy, target_entropy=-1.0).backward()
    assert log_temperature.grad < 0  # gradient descent raises nu
    log_temperature.grad = None
    sac.temperature_loss(log_temperature, torch.full((10,), -3.0), target_entropy=-1.0).backward()
    assert log_temperature.grad > 0


def test_sac_reaches_minus_200_on_pendulum_with_its_defaults():
    """With its defaults, SAC reaches a mean evaluation return of -200 on Pendulum-v1 (20 fresh
    episodes of the deterministic policy c tanh(m_theta(s)), evaluated every 1,000 steps) within
    12,000 environment steps.  Nothing was tuned for SAC: its settings are the shared off-policy
    ones and the papers'.  Checked on seeds 0-19: every seed reached -200, after 4,000 to 8,000
    steps (median 5,000); seed 1 is one of the quickest, to keep the suite short.  (The missing
    tanh correction still learns Pendulum; the unit tests above are what catch it.)"""
    config = sac.Config(eval_every_steps=1_000, eval_episodes=20, stop_return=-200.0, progress=False)
    _, history = sac.train("Pendulum-v1", config, seed=1)
    evaluations = history.dropna(subset=["eval_return"])
    assert evaluations.eval_return.iloc[-1] >= -200, evaluations.eval_return.tolist()
    assert evaluations.step.iloc[-1] <= 12_000
