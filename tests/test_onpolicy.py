"""pgcourse.algos.onpolicy: explained variance, minibatch indices, the approximate KL."""

import numpy as np
import torch
from torch.distributions import Categorical, kl_divergence

from pgcourse.algos.onpolicy import approx_kl, explained_variance, minibatches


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
