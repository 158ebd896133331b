"""TD3's three changes to DDPG: clipped double-Q, target policy smoothing, delayed updates."""

import types

import torch

import pgcourse  # noqa: F401
from pgcourse.algos import td3
from pgcourse.policies import DeterministicMLP, QMLP


class ConstantActor(torch.nn.Module):
    """mu(s) = value for every state (so the target action is known exactly)."""

    def __init__(self, value):
        super().__init__()
        self.value = value

    def forward(self, obs):
        return torch.full((len(obs), 1), self.value)


class LinearTwin(torch.nn.Module):
    """Q1(s, a) = a + s_0, Q2(s, a) = 3 a - s_0: two critics that disagree, in known ways."""

    def forward(self, obs, action):
        a = action[:, 0]
        return a + obs[:, 0], 3 * a - obs[:, 0]


def test_smoothed_target_action_clips_the_noise_then_the_action():
    actor = ConstantActor(1.5)
    z = torch.tensor([[0.1], [10.0], [-10.0], [-1.0]])
    a = td3.smoothed_target_action(actor, torch.zeros(4, 3), z, noise_scale=0.4, noise_clip=1.0, low=-2.0, high=2.0)
    # 1.5 + 0.04; 1.5 + clip(4) = 2.5 -> 2.0; 1.5 + clip(-4) = 0.5; 1.5 - 0.4
    assert torch.allclose(a[:, 0], torch.tensor([1.54, 2.0, 0.5, 1.1]))


def test_clipped_double_q_takes_the_minimum_and_stops_at_terminal_states():
    next_obs = torch.tensor([[1.0, 0, 0], [0.0, 0, 0], [-1.0, 0, 0]])
    next_actions = torch.tensor([[1.0], [1.0], [-1.0]])
    rewards = torch.tensor([1.0, 2.0, 3.0])
    terminated = torch.tensor([0.0, 0.0, 1.0])
    y = td3.clipped_double_q_targets(rewards, next_obs, next_actions, terminated, LinearTwin(), gamma=0.5)
    # Q1 = [2, 1, -2], Q2 = [2, 3, -2]; min = [2, 1, -2] (the mean would give 2 in the middle)
    assert torch.allclose(y, torch.tensor([1 + 0.5 * 2, 2 + 0.5 * 1, 3.0]))
    assert not y.requires_grad


def test_td3_targets_use_the_target_actor_with_smoothing():
    batch = types.SimpleNamespace(next_obs=torch.zeros(2, 3), rewards=torch.zeros(2), terminated=torch.zeros(2))
    z = torch.tensor([[1.0], [-1.0]])
    y = td3.td3_targets(batch, ConstantActor(0.5), LinearTwin(), 1.0, z, 0.2, 0.5, -2.0, 2.0)
    # target actions 0.7 and 0.3; min(a, 3a) = a for a > 0
    assert torch.allclose(y, torch.tensor([0.7, 0.3]))


def test_critic_loss_trains_both_critics_on_one_target():
    torch.manual_seed(0)
    critic = td3.TwinQ(3, 1, (8,))
    obs, actions, y = torch.randn(16, 3), torch.randn(16, 1), torch.randn(16)
    q1, q2 = critic(obs, actions)
    loss = td3.critic_loss(critic, obs, actions, y)
    assert torch.allclose(loss, (q1 - y).pow(2).mean() + (q2 - y).pow(2).mean())
    loss.backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in critic.parameters())


def test_actor_and_targets_move_once_every_policy_delay_steps_and_the_probe_adds_columns(monkeypatch):
    calls = []
    real = td3.ddpg.update_actor
    monkeypatch.setattr(td3.ddpg, "update_actor", lambda *args: calls.append(1) or real(*args))
    polyaks = []
    real_polyak = td3.polyak_update
    monkeypatch.setattr(td3, "polyak_update", lambda *args: polyaks.append(1) or real_polyak(*args))
    config = td3.Config(total_steps=300, warmup_steps=100, log_every_steps=100, batch_size=8,
                        hidden=(8,), policy_delay=4, progress=False,
                        probe=lambda actor, critic, buffer: {"stored": len(buffer)})
    _, history = td3.train("Pendulum-v1", config, seed=0)
    assert history["stored"].tolist() == history["step"].tolist() == [100, 200, 300]  # the probe's column
    # critic steps after every step from the 100th to the 300th: 201 of them, 50 actor steps
    assert history["critic_loss"].notna().all() and len(calls) == 201 // 4
    assert len(polyaks) == 2 * len(calls)  # the actor's target and the critics' target


def test_td3_reaches_minus_200_on_pendulum_with_its_defaults():
    """With its defaults, TD3 reaches a mean evaluation return of -200 on Pendulum-v1 (20 fresh
    episodes of the deterministic policy, evaluated every 1,000 steps) within 15,000 environment
    steps.  Nothing was tuned for TD3: its settings are the shared off-policy ones and the paper's.
    Checked on seeds 0-19: every seed reached -200, after 6,000 to 10,000 steps (median 7,000);
    seed 14 is one of the quickest, to keep the suite short."""
    config = td3.Config(eval_every_steps=1_000, eval_episodes=20, stop_return=-200.0, progress=False)
    _, history = td3.train("Pendulum-v1", config, seed=14)
    evaluations = history.dropna(subset=["eval_return"])
    assert evaluations.eval_return.iloc[-1] >= -200, evaluations.eval_return.tolist()
    assert evaluations.step.iloc[-1] <= 15_000
