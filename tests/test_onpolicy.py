"""pgcourse.algos.onpolicy: explained variance, minibatch indices, the approximate KL, flat batches."""

import numpy as np
import torch
from torch.distributions import Categorical, kl_divergence

from pgcourse.algos.onpolicy import approx_kl, explained_variance, flat_batch, minibatches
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


def test_flat_batch_keeps_each_step_with_its_own_observation_action_and_log_prob():
    from pgcourse.policies import CategoricalMLP

    torch.manual_seed(0)
    envs = make_vec_env("CartPole-v1", 3)
    policy = CategoricalMLP(4, 2, hidden=(8,))
    batch = Collector(envs, seed=0).segment(policy, 5).to_torch()
    envs.close()
    flat = flat_batch(batch)
    assert flat.obs.shape == (15, 4) and flat.actions.shape == flat.rewards.shape == flat.log_probs.shape == (15,)
    # step t of environment i is row t * N + i, with every field of that step
    for t in range(5):
        for i in range(3):
            row = t * 3 + i
            torch.testing.assert_close(flat.obs[row], batch.obs[t, i])
            assert flat.actions[row] == batch.actions[t, i] and flat.log_probs[row] == batch.log_probs[t, i]
    with torch.no_grad():  # so the log-probabilities are still those of the flat observations
        torch.testing.assert_close(policy(flat.obs).log_prob(flat.actions), flat.log_probs)
