"""SVG's pieces: reparameterisation, inferred noise, the rollout objective, the registry, learning."""

import gymnasium as gym
import numpy as np
import torch

import pgcourse  # noqa: F401
from pgcourse import algos
from pgcourse.algos import svg
from pgcourse.envs import pointmass as pm
from pgcourse.policies import DeterministicMLP, QMLP
from pgcourse.rollout import evaluate


def test_reparameterized_action_has_the_pathwise_gradient():
    mean = torch.nn.Linear(2, 1)
    obs, z = torch.randn(5, 2), torch.randn(5, 1)
    a = svg.reparameterized_action(mean, obs, 0.3, z)
    assert torch.allclose(a, mean(obs) + 0.3 * z)
    (grad,) = torch.autograd.grad(a.sum(), mean.weight)
    assert torch.allclose(grad, obs.sum(0, keepdim=True))  # da/dW = s: the noise adds no gradient


def test_inferred_policy_noise_recovers_the_drawn_noise():
    mean = torch.nn.Linear(2, 1)
    obs, z = torch.randn(7, 2), torch.randn(7, 1)
    actions = (mean(obs) + 0.2 * z).detach()
    inferred = svg.infer_policy_noise(mean, obs, actions, 0.2)
    assert torch.allclose(inferred, z, atol=1e-6) and not inferred.requires_grad


def test_replayed_episodes_are_the_real_ones_and_the_gradient_is_exact():
    """With the noise inferred from real episodes, the model replays them exactly; and the return's
    gradient (autograd through 100 steps) matches central finite differences."""
    torch.manual_seed(0)
    env = gym.make("pgcourse/PointMass-v0")
    mean = DeterministicMLP(2, 1, (8,)).double()
    rng = np.random.default_rng(0)
    s0, obs, actions, next_obs, returns = [], [], [], [], []
    for episode in range(3):
        o, _ = env.reset(seed=episode)
        s0.append(o)
        rows, total = [], 0.0
        for _ in range(pm.HORIZON):
            with torch.no_grad():
                a = mean(torch.tensor(o, dtype=torch.float64)).numpy() + 0.2 * rng.standard_normal(1)
            o2, r, _, _, _ = env.step(a.astype(np.float32))
            rows.append((o, a.astype(np.float32), o2))
            total, o = total + r, o2
        obs.append([r[0] for r in rows]), actions.append([r[1] for r in rows]), next_obs.append([r[2] for r in rows])
        returns.append(total)
    obs, actions, next_obs = (torch.tensor(np.array(x), dtype=torch.float64).transpose(0, 1)
                              for x in (obs, actions, next_obs))
    z = svg.infer_policy_noise(mean, obs, actions, 0.2)
    w = next_obs - pm.model_step(obs, actions)[0]
    replayed = svg.rollout_return(mean, pm.model_step, obs[0], z, w, 0.2)
    assert np.allclose(replayed.detach().numpy(), returns, rtol=1e-4)

    weight = mean.net[-2].weight  # the last linear layer
    (grad,) = torch.autograd.grad(replayed.sum(), weight)
    eps, fd = 1e-6, torch.zeros_like(weight)
    for i in range(weight.numel()):
        with torch.no_grad():
            weight.view(-1)[i] += eps
            up = svg.rollout_return(mean, pm.model_step, obs[0], z, w, 0.2).sum()
            weight.view(-1)[i] -= 2 * eps
            down = svg.rollout_return(mean, pm.model_step, obs[0], z, w, 0.2).sum()
            weight.view(-1)[i] += eps
        fd.view(-1)[i] = (up - down) / (2 * eps)
    assert torch.allclose(grad, fd, rtol=1e-5, atol=1e-7)


def test_svg0_actor_loss_sign_and_critic_untouched():
    torch.manual_seed(2)
    mean, critic = DeterministicMLP(3, 1, (16,)), QMLP(3, 1, (16,))
    obs, z = torch.randn(32, 3), torch.randn(32, 1)
    opt = torch.optim.Adam(mean.parameters(), lr=1e-2)
    q0 = -svg.svg0_actor_loss(mean, critic, obs, 0.1, z).item()
    critic.requires_grad_(False)
    for _ in range(10):
        opt.zero_grad()
        svg.svg0_actor_loss(mean, critic, obs, 0.1, z).backward()
        opt.step()
    assert -svg.svg0_actor_loss(mean, critic, obs, 0.1, z).item() > q0


def test_registered_under_their_names():
    assert algos.get("svginf").train is svg.train_svginf
    assert algos.get("svg0").DEFAULT_ENV == "Pendulum-v1"
    assert algos.get("ddpg").Config().total_steps == 30_000


def test_svginf_approaches_the_lqr_optimum():
    """4,000 steps of SVG(inf) bring the point mass within 20% of the LQR controller's return on
    the same 20 evaluation episodes (the untrained policy is about 4 times worse); checked on
    seeds 0-19."""
    config = svg.InfConfig(total_steps=4_000, progress=False)
    policy, _ = svg.train_svginf("pgcourse/PointMass-v0", config, seed=0)
    learned = evaluate("pgcourse/PointMass-v0", policy, 20, seed=123)
    lqr = evaluate("pgcourse/PointMass-v0", pm.lqr_policy(), 20, seed=123)
    assert learned > 1.2 * lqr
