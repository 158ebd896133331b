"""pgcourse.algos.onpolicy: explained variance, minibatch indices, the approximate KL; Batch.flatten."""

import dataclasses

import numpy as np
import torch
from torch.distributions import Categorical, kl_divergence

from pgcourse.algos.onpolicy import approx_kl, explained_variance, minibatches
from pgcourse.rollout import Collector, make_vec_env


def test_explained_variance():
    targets = np.array([1.0, 2.0, 3.0, 4.0])
    assert explained_variance(targets, targets) == 1.0
    assert explained_variance(np.full(4, targets.mean()), targets) == 0.0
    assert explained_variance(targets + 1.0, targets) == 1.0  # a constant offset is not variance
    np.testing.assert_allclose(explained_variance(targets[::-1], targets), 1 - 20 / 5)
    assert np.isnan(explained_variance(targets, np.ones(4)))


def test_minibatches_cover_every_index_once():
    batches = minibatches(10, 4, torch.Generator().manual_seed(0))
    assert [len(b) for b in batches] == [4, 4, 2]
    assert sorted(torch.cat(batches).tolist()) == list(range(10))
    again = minibatches(10, 4, torch.Generator().manual_seed(0))
    assert all(torch.equal(a, b) for a, b in zip(batches, again))
    assert torch.cat(batches).tolist() != list(range(10))  # shuffled


def test_approx_kl_estimates_the_kl_of_old_to_new():
    g = torch.Generator().manual_seed(0)
    old, new = Categorical(logits=torch.tensor([0.0, 2.0, -1.0])), Categorical(logits=torch.tensor([1.0, 0.0, 0.5]))
    a = torch.multinomial(old.probs, 200_000, replacement=True, generator=g)
    estimate = approx_kl(old.log_prob(a), new.log_prob(a))
    exact = kl_divergence(old, new)  # KL(old || new), the direction of the estimate
    torch.testing.assert_close(estimate, exact, atol=0.01, rtol=0)
    assert abs(kl_divergence(new, old) - exact) > 0.05  # the other direction is measurably different
    assert approx_kl(old.log_prob(a), old.log_prob(a)) == 0
    # every term is >= 0: even one action that the new policy likes more gives a positive estimate
    # (the plain mean of -log w, also unbiased, would be negative here)
    liked = torch.tensor([0])
    assert new.log_prob(liked) > old.log_prob(liked)
    assert approx_kl(old.log_prob(liked), new.log_prob(liked)) > 0


def test_flatten_keeps_each_step_with_every_field_of_that_step():
    from pgcourse.policies import CategoricalMLP, ValueMLP

    torch.manual_seed(0)
    envs = make_vec_env("CartPole-v1", 3)
    policy, critic = CategoricalMLP(4, 2, hidden=(8,)), ValueMLP(4, hidden=(8,))
    # 40 steps of a random policy end episodes, so terminated and next_values vary within a column
    batch = Collector(envs, seed=0).segment(policy, 40, value_fn=critic)
    envs.close()
    assert batch.terminated.any()
    fields = ("obs", "actions", "rewards", "terminated", "truncated", "log_probs", "next_obs", "values", "next_values")
    for data in (batch, batch.to_torch()):
        flat = data.flatten()
        assert flat.num_steps == data.num_steps == 120
        assert flat.episode_returns == data.episode_returns and flat.episode_lengths == data.episode_lengths
        for name in fields:
            column, rows = getattr(data, name), getattr(flat, name)
            assert rows.shape == (120, *column.shape[2:]), name
            # step t of environment i is row t * N + i, in every field
            for t in (0, 7, 39):
                for i in range(3):
                    assert (rows[t * 3 + i] == column[t, i]).all(), (name, t, i)
        assert (flat.episode_ends == data.episode_ends.reshape(-1)).all()
    with torch.no_grad():  # so the log-probabilities are still those of the flat observations
        flat = batch.to_torch().flatten()
        torch.testing.assert_close(policy(flat.obs).log_prob(flat.actions), flat.log_probs)
    stream = dataclasses.replace(batch.flatten())  # a (T,) batch is already flat
    assert all((getattr(stream.flatten(), name) == getattr(stream, name)).all() for name in fields)
