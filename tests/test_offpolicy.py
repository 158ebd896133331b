"""The off-policy skeleton: the run, the replay loop's schedule and rows, the behaviour, frozen."""

import numpy as np
import pytest
import torch

import pgcourse  # noqa: F401
from pgcourse.algos.offpolicy import GaussianBehaviour, OffPolicyConfig, OffPolicyRun, frozen, replay_loop


def _config(**kwargs):
    settings = dict(total_steps=600, warmup_steps=250, log_every_steps=200, batch_size=8, progress=False)
    return OffPolicyConfig(**{**settings, **kwargs})


def test_replay_loop_updates_after_every_step_once_warm_and_logs_means():
    calls = []  # (steps taken when update was called, batch size)

    with OffPolicyRun("test", "Pendulum-v1", _config(), seed=0) as run:
        actor = run.make_actor((8,))
        behaviour_calls = []

        def behaviour(obs):
            behaviour_calls.append(run.steps)
            return actor(obs)

        def update(batch):
            calls.append((run.steps, len(batch.obs)))
            return {"loss": float(run.steps)}

        _, history = replay_loop(run, behaviour, update, learner=actor)

    steps = [s for s, _ in calls]
    assert steps == list(range(250, 601))  # after every step from the end of the warm-up on
    assert all(n == 8 for _, n in calls)
    assert behaviour_calls == list(range(250, 600))  # the warm-up's actions are uniform, not behaviour's
    assert history["step"].tolist() == [200, 400, 600]
    assert np.isnan(history["loss"].iloc[0])  # no update in the first row
    assert history["loss"].iloc[1] == pytest.approx(np.mean(range(250, 401)))
    assert history["loss"].iloc[2] == pytest.approx(np.mean(range(401, 601)))
    assert history["episodes"].tolist() == [1, 1, 1] and history["mean_return"].notna().all()


def test_run_knows_the_action_box_and_its_actor_spans_it():
    with OffPolicyRun("test", "Pendulum-v1", _config(), seed=0) as run:
        assert (run.obs_dim, run.act_dim) == (3, 1)
        assert np.array_equal(run.action_low, [-2.0]) and np.array_equal(run.action_high, [2.0])
        assert torch.equal(run.action_scale, torch.tensor([2.0]))
        assert torch.equal(run.action_offset, torch.tensor([0.0]))
        actor = run.make_actor((8,))
        with torch.no_grad():
            actor.net[-2].bias.fill_(50.0)
        assert actor(torch.zeros(3)).item() == pytest.approx(2.0)
        assert run.make_q((8,))(torch.zeros(5, 3), torch.zeros(5, 1)).shape == (5,)


def test_two_runs_with_one_seed_give_the_same_history():
    def history(seed):
        with OffPolicyRun("test", "Pendulum-v1", _config(total_steps=400), seed=seed) as run:
            actor = run.make_actor((8,))
            behaviour = GaussianBehaviour(actor, 0.3, run.generator)
            replay_loop(run, behaviour, lambda batch: {"r": batch.rewards.mean().item()}, actor)
            return run.buffer.data["drawn_actions"][:400].copy(), run.table()["r"].tolist()

    torch.manual_seed(123)
    first = history(0)
    torch.manual_seed(456)  # the caller's generator state does not matter
    again = history(0)
    assert np.array_equal(first[0], again[0]) and first[1][1:] == again[1][1:]
    assert not np.array_equal(first[0], history(1)[0])


def test_gaussian_behaviour_draws_around_the_mean_with_its_log_density():
    generator = torch.Generator().manual_seed(0)
    mean = torch.tensor([1.0, -2.0])
    behaviour = GaussianBehaviour(lambda obs: mean, torch.tensor([0.5, 2.0]), generator)
    draws = [behaviour(torch.zeros(3)) for _ in range(4000)]
    actions = torch.stack([a for a, _ in draws])
    assert torch.allclose(actions.mean(0), mean, atol=0.1)
    assert torch.allclose(actions.std(0), torch.tensor([0.5, 2.0]), rtol=0.05)
    a, log_prob = draws[0]
    expected = -0.5 * (((a - mean) / torch.tensor([0.5, 2.0])) ** 2).sum() - np.log(0.5 * 2.0) - np.log(2 * np.pi)
    assert log_prob.item() == pytest.approx(expected.item(), rel=1e-5)


def test_frozen_turns_gradients_back_on_even_after_an_error():
    net = torch.nn.Linear(2, 1)
    with pytest.raises(RuntimeError):
        with frozen(net):
            assert not any(p.requires_grad for p in net.parameters())
            raise RuntimeError("a failing step")
    assert all(p.requires_grad for p in net.parameters())
