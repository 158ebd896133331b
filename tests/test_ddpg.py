"""DDPG's pieces: the replay buffer, the collector, the TD target, the two updates, Polyak."""

import copy

import gymnasium as gym
import numpy as np
import pytest
import torch

import pgcourse  # noqa: F401
from pgcourse.algos import ddpg
from pgcourse.policies import DeterministicMLP, QMLP, polyak_update
from pgcourse.algos.offpolicy import GaussianBehaviour, OffPolicyConfig, OffPolicyRun
from pgcourse.replay import ReplayBuffer, StepCollector


def _filled_buffer(seed=0, n=50, capacity=1000):
    buffer = ReplayBuffer(3, 1, capacity, seed=seed)
    for i in range(n):
        buffer.add([i, 0, 0], [0.1 * i], float(i), [i + 1, 0, 0], i % 7 == 6, i % 11 == 10, i // 5, i % 5)
    return buffer


def test_buffer_sampling_is_seeded_and_keeps_terminated_and_truncated_apart():
    a, b = _filled_buffer(seed=1).sample(64), _filled_buffer(seed=1).sample(64)
    assert torch.equal(a.obs, b.obs)
    assert not torch.equal(a.obs, _filled_buffer(seed=2).sample(64).obs)
    i = a.obs[:, 0].long()
    assert torch.equal(a.rewards, i.float())
    assert torch.equal(a.terminated, (i % 7 == 6).float())
    assert torch.equal(a.truncated, (i % 11 == 10).float())


def test_buffer_is_a_ring():
    buffer = _filled_buffer(n=30, capacity=10)
    assert len(buffer) == 10
    assert set(buffer.sample(500).rewards.tolist()) == set(range(20, 30))


def test_collector_stores_whole_episodes_with_executed_and_drawn_actions():
    env = gym.make("pgcourse/PointMass-v0")
    buffer = ReplayBuffer(2, 1, 1000, seed=0)
    collector = StepCollector(env, buffer, seed=0)
    generator = torch.Generator().manual_seed(0)
    behaviour = GaussianBehaviour(lambda obs: torch.full((1,), 0.9), 1.0, generator)
    for _ in range(250):
        collector.step(behaviour)
    assert len(collector.episode_returns) == 2
    episodes = buffer.episodes(5)
    assert len(episodes) == 2 and all(len(e.t) == 100 for e in episodes)
    first = episodes[0]
    assert torch.equal(first.t, torch.arange(100))
    assert torch.equal(first.obs[1:], first.next_obs[:-1])  # consecutive, in time order
    assert first.truncated[-1] == 1 and first.truncated[:-1].sum() == 0 and first.terminated.sum() == 0
    low, high = env.action_space.low[0], env.action_space.high[0]
    assert first.drawn_actions.max() > high and first.drawn_actions.min() < low  # as drawn
    assert torch.equal(first.actions, first.drawn_actions.clamp(low, high))  # as executed
    expected = torch.distributions.Normal(0.9, 1.0).log_prob(first.drawn_actions).sum(-1)
    assert torch.allclose(first.log_probs, expected)  # the behaviour's log-density of the drawn action


def test_warmup_actions_are_seeded():
    def warmup(seed):
        env = gym.make("Pendulum-v1")
        buffer = ReplayBuffer(3, 1, 100, seed=seed)
        collector = StepCollector(env, buffer, seed=seed)
        return [collector.step(None)[1] for _ in range(5)]

    assert np.array_equal(warmup(4), warmup(4))
    assert not np.array_equal(warmup(4), warmup(5))


def test_warmup_stores_the_uniform_log_density():
    env = gym.make("Pendulum-v1")  # actions in [-2, 2]: density 1/4
    buffer = ReplayBuffer(3, 1, 100, seed=0)
    collector = StepCollector(env, buffer, seed=0)
    collector.step(None)
    assert np.isclose(buffer.data["log_probs"][0], -np.log(4.0))
    assert np.array_equal(buffer.data["actions"][0], buffer.data["drawn_actions"][0])


class _AsymmetricBox(gym.Env):
    """A one-step environment whose two action dimensions have different, asymmetric bounds."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
    action_space = gym.spaces.Box(np.array([-1.0, 0.0], np.float32), np.array([1.0, 4.0], np.float32))

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(3, np.float32), {}

    def step(self, action):
        return np.zeros(3, np.float32), 0.0, True, False, {}


gym.register("test/AsymmetricBox-v0", entry_point=_AsymmetricBox)


def test_actor_spans_an_asymmetric_action_box_per_dimension():
    """scale = (high - low) / 2 and offset = (high + low) / 2 for each dimension: a saturated actor
    reaches exactly low and high (a scale of high[0] for every dimension would not)."""
    config = OffPolicyConfig(total_steps=1, progress=False)
    with OffPolicyRun("test", "test/AsymmetricBox-v0", config, seed=0) as run:
        actor = run.make_actor((4,))
    last = actor.net[-2]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.fill_(50.0)
        assert np.allclose(actor(torch.zeros(3)).numpy(), [1.0, 4.0])
        last.bias.fill_(-50.0)
        assert np.allclose(actor(torch.zeros(3)).numpy(), [-1.0, 0.0])


def _nets(seed=0):
    torch.manual_seed(seed)
    return DeterministicMLP(3, 1, (16, 16), action_scale=2.0), QMLP(3, 1, (16, 16))


def test_critic_targets_bootstrap_unless_terminated():
    actor, critic = _nets()
    next_obs = torch.randn(4, 3)
    rewards = torch.tensor([1.0, 2.0, 3.0, 4.0])
    terminated = torch.tensor([0.0, 1.0, 0.0, 1.0])
    y = ddpg.critic_targets(rewards, next_obs, terminated, actor, critic, gamma=0.9)
    q_next = critic(next_obs, actor(next_obs)).detach()
    expected = rewards + 0.9 * torch.tensor([1.0, 0.0, 1.0, 0.0]) * q_next
    assert torch.allclose(y, expected)
    assert not y.requires_grad


def test_update_critic_leaves_the_targets_alone_and_lowers_the_loss():
    actor, critic = _nets()
    target_actor, target_critic = copy.deepcopy(actor), copy.deepcopy(critic)
    before = [p.clone() for p in [*target_actor.parameters(), *target_critic.parameters()]]
    batch = _filled_buffer().sample(32)
    batch.obs, batch.next_obs = batch.obs / 50, batch.next_obs / 50
    opt = torch.optim.Adam(critic.parameters(), lr=1e-2)
    losses = [ddpg.update_critic(critic, opt, batch, target_actor, target_critic, 0.99) for _ in range(20)]
    assert losses[-1] < losses[0]
    after = [*target_actor.parameters(), *target_critic.parameters()]
    assert all(torch.equal(a, b) for a, b in zip(before, after))
    assert all(p.grad is None for p in after)


def test_update_actor_climbs_q_and_does_not_touch_the_critic():
    actor, critic = _nets(1)
    obs = torch.randn(64, 3)
    critic_before = [p.clone() for p in critic.parameters()]
    opt = torch.optim.Adam(actor.parameters(), lr=1e-2)
    q_before = critic(obs, actor(obs)).mean().item()
    for _ in range(10):
        ddpg.update_actor(actor, critic, opt, obs)
    assert critic(obs, actor(obs)).mean().item() > q_before  # the sign: ascent on Q
    assert all(torch.equal(a, b) for a, b in zip(critic_before, critic.parameters()))
    assert all(p.grad is None or not p.grad.any() for p in critic.parameters())
    assert all(p.requires_grad for p in critic.parameters())


@pytest.mark.parametrize("xi", [0.0, 0.25, 1.0])
def test_polyak_update(xi):
    target, source = torch.nn.Linear(3, 2), torch.nn.Linear(3, 2)
    expected = [(1 - xi) * t.detach() + xi * s.detach() for t, s in zip(target.parameters(), source.parameters())]
    polyak_update(target, source, xi)
    assert all(torch.allclose(t, e) for t, e in zip(target.parameters(), expected))


def test_ddpg_reaches_minus_200_on_pendulum_with_its_defaults():
    """With its defaults, DDPG reaches a mean evaluation return of -200 on Pendulum-v1 (20 fresh
    episodes of the deterministic policy, evaluated every 1,000 steps) within 10,000 environment
    steps; the untrained policy scores about -1,200 to -1,600.  Checked on seeds 0-19: every seed
    reached -200, after 4,000 to 6,000 steps; seed 12 is one of the quickest, to keep the suite
    short."""
    config = ddpg.Config(total_steps=10_000, eval_every_steps=1_000, eval_episodes=20, stop_return=-200.0,
                         progress=False)
    _, history = ddpg.train("Pendulum-v1", config, seed=12)
    evaluations = history.dropna(subset=["eval_return"])
    assert evaluations.eval_return.iloc[0] < -1_000  # it starts far from the goal
    assert evaluations.eval_return.iloc[-1] >= -200, evaluations.eval_return.tolist()
