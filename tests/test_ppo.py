"""pgcourse.algos.ppo and trpo: the losses against hand computations, the adaptive beta, the
history columns, continuous actions, and seeded learning checks."""

import dataclasses

import numpy as np
import pytest
import torch

from pgcourse import algos, policies, trust_region
from pgcourse.algos import onpolicy, ppo, trpo
from pgcourse.algos import run as run_module


def test_clipped_surrogate_matches_a_hand_computation():
    # ratios w = 0.5, 0.9, 1.1, 1.5 on both sides of the clip [0.8, 1.2], both advantage signs.
    w = torch.tensor([0.5, 0.9, 1.1, 1.5, 0.5, 0.9, 1.1, 1.5])
    A = torch.tensor([2.0, 2.0, 2.0, 2.0, -1.0, -1.0, -1.0, -1.0])
    # A > 0: min(wA, clip(w)A) = 0.5*2, 0.9*2, 1.1*2, 1.2*2 (clipped above only)
    # A < 0: min(wA, clip(w)A) = -0.8, -0.9, -1.1, -1.5      (clipped below only)
    expected = -np.mean([1.0, 1.8, 2.2, 2.4, -0.8, -0.9, -1.1, -1.5])
    old = torch.log(torch.full((8,), 0.4))
    loss = ppo.clipped_surrogate_loss(old + torch.log(w), old, A, clip=0.2)
    assert loss.item() == pytest.approx(expected, rel=1e-6)


def test_clipped_surrogate_gradient_vanishes_only_where_clipped_and_favourable():
    w = torch.tensor([0.5, 1.5, 0.5, 1.5, 1.0])
    A = torch.tensor([1.0, 1.0, -1.0, -1.0, 1.0])
    log_probs = torch.log(w).requires_grad_()
    ppo.clipped_surrogate_loss(log_probs, torch.zeros(5), A, clip=0.2).backward()
    # d(-w A / n)/d log w = -w A / n where the unclipped term is the min, 0 where the clip is.
    expected = torch.tensor([-0.5, 0.0, 0.0, 1.5, -1.0]) / 5
    torch.testing.assert_close(log_probs.grad, expected)


def test_kl_penalty_loss_matches_a_hand_computation():
    log_probs = torch.log(torch.tensor([0.2, 0.6]))
    old = torch.log(torch.tensor([0.4, 0.3]))
    A = torch.tensor([1.0, -2.0])
    loss = ppo.kl_penalty_loss(log_probs, old, A, kl=torch.tensor(0.05), beta=3.0)
    assert loss.item() == pytest.approx(-((0.5 * 1.0 + 2.0 * -2.0) / 2 - 3.0 * 0.05))


@pytest.mark.parametrize("kl, beta", [
    (0.016, 2.0),    # above 1.5 d_targ = 0.015: double
    (0.015, 1.0),    # on the boundary: keep
    (0.01, 1.0),     # at the target: keep
    (0.0067, 1.0),   # just above d_targ / 1.5 = 0.00667: keep
    (0.006, 0.5),    # below d_targ / 1.5: halve
])
def test_adaptive_beta(kl, beta):
    assert ppo.update_beta(1.0, kl, kl_target=0.01) == pytest.approx(beta)


def test_clip_fraction_and_approx_kl():
    old = torch.zeros(4)
    log_probs = torch.log(torch.tensor([0.7, 0.95, 1.1, 1.3]))
    assert ppo.clip_fraction(log_probs, old, 0.2).item() == pytest.approx(0.5)
    w = torch.tensor([0.7, 0.95, 1.1, 1.3])
    assert onpolicy.approx_kl(old, log_probs).item() == pytest.approx(((w - 1) - torch.log(w)).mean().item())


def test_the_shared_pieces_are_those_of_onpolicy():
    assert ppo.approx_kl is onpolicy.approx_kl and ppo.minibatches is onpolicy.minibatches
    assert ppo.explained_variance is trpo.explained_variance is onpolicy.explained_variance
    assert ppo.advantages_and_targets is trpo.advantages_and_targets is onpolicy.advantages_and_targets
    assert ppo.detached is trpo.detached is policies.detached is trust_region.detached


@pytest.mark.parametrize("objective", ["clip", "kl"])
def test_ppo_history_columns(objective):
    config = ppo.Config(total_steps=512, num_envs=4, n_steps=32, epochs=2, objective=objective)
    _, history = ppo.train("CartPole-v1", config, seed=0)
    for column in ["step", "mean_return", "wall_time", "kl", "approx_kl", "clip_fraction", "beta",
                   "policy_loss", "value_loss", "entropy", "explained_variance"]:
        assert column in history
    assert len(history) == 4 and history["kl"].gt(0).all()
    if objective == "kl":
        assert history["beta"].iloc[0] == 1.0 and history["beta"].notna().all()
    else:
        assert history["beta"].isna().all()


def test_ppo_kl_objective_adapts_beta_from_the_measured_kl():
    config = ppo.Config(total_steps=2048, num_envs=4, n_steps=64, epochs=4, objective="kl")
    _, history = ppo.train("CartPole-v1", config, seed=0)
    beta, kl = history["beta"].to_numpy(), history["kl"].to_numpy()
    for i in range(len(history) - 1):
        assert beta[i + 1] == pytest.approx(ppo.update_beta(beta[i], kl[i], config.kl_target))


def test_ppo_on_pendulum_runs_with_a_gaussian_policy_and_its_defaults():
    config = dataclasses.replace(ppo.default_config("Pendulum-v1"), total_steps=1024, epochs=1)
    assert config.gamma == 0.9 and config.num_envs * config.n_steps == 2048
    policy, history = ppo.train("Pendulum-v1", config, seed=0)
    assert hasattr(policy, "log_std") and len(history) == 1 and np.isfinite(history["kl"]).all()


def test_trpo_steps_stay_inside_the_trust_region():
    config = trpo.Config(total_steps=2048, num_envs=4, n_steps=128)
    _, history = trpo.train("CartPole-v1", config, seed=0)
    assert (history["kl"] <= config.max_kl).all() and (history["kl"] > 0).all()
    assert (history["improvement"] > 0).all()


def test_train_restores_torch_threads_and_rng():
    threads = torch.get_num_threads()
    torch.manual_seed(123)
    expected = torch.rand(1)
    torch.manual_seed(123)
    trpo.train("CartPole-v1", trpo.Config(total_steps=256, num_envs=2, n_steps=128), seed=5)
    assert torch.get_num_threads() == threads and torch.equal(torch.rand(1), expected)


def test_algorithms_are_registered():
    assert algos.get("ppo") is ppo and algos.get("trpo") is trpo


def first_eval_above(module, config, seed, target):
    _, history = module.train("CartPole-v1", config, seed=seed)
    hits = history[history["eval_return"] >= target]
    return int(hits["step"].iloc[0]) if len(hits) else None


# Learning checks.  The thresholds hold on seeds 0-19 (checked with these settings, evaluations
# every 1,024 steps on fresh episodes: PPO needed at most 16,420 steps, TRPO at most 29,787); the
# tests run two seeds and stop at the threshold.
@pytest.mark.parametrize("seed", [0, 1])
def test_ppo_learns_cartpole(seed):
    config = ppo.Config(total_steps=40_000, eval_every_steps=1024, stop_return=400)
    assert first_eval_above(ppo, config, seed, 400) is not None


@pytest.mark.parametrize("seed", [0, 1])
def test_trpo_learns_cartpole(seed):
    config = trpo.Config(total_steps=80_000, eval_every_steps=1024, stop_return=400)
    assert first_eval_above(trpo, config, seed, 400) is not None


@pytest.mark.parametrize("method", ["TRPO", "PPO KL penalty"])
def test_chapter_8_cache_is_what_its_script_gives(method, tmp_path):
    import sys
    from pathlib import Path

    import pandas as pd

    from pgcourse.reproduce import record_numerics

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import trust_region_curves

    cached = pd.read_csv(trust_region_curves.OUT)
    trust_region_curves.check(cached, method, seed=1, total_steps=3_000)
    tampered = tmp_path / "trust_regions.csv"
    record_numerics(tampered)  # as if written here: only an exact match will do
    with pytest.raises(RuntimeError, match="out of date"):
        trust_region_curves.check(cached.assign(kl=cached.kl * 1.01), method, seed=1, total_steps=3_000,
                                  csv=tampered)


def test_chapter_8_cache_merge_replaces_only_the_methods_rerun():
    """``trust_region_curves.py --methods``: the rows of the re-run methods are replaced in place,
    every other line is kept byte for byte."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import trust_region_curves

    text = ("method,seed,step\nVPG lr=0.1,0,7.50001\nPPO clip,0,1\nPPO clip,1,2\nPPO Pendulum,0,3\n"
            "TRPO,0,0.1\n")
    new = {"PPO clip": ["PPO clip,0,10\n"], "PPO Pendulum": ["PPO Pendulum,0,30\n", "PPO Pendulum,1,31\n"]}
    assert trust_region_curves.merged(text, new, ["PPO clip", "PPO Pendulum"]) == (
        "method,seed,step\nVPG lr=0.1,0,7.50001\nPPO clip,0,10\nPPO Pendulum,0,30\nPPO Pendulum,1,31\n"
        "TRPO,0,0.1\n")
    assert trust_region_curves.merged(text, {"PPO KL penalty": ["PPO KL penalty,0,5\n"]}, ["PPO KL penalty"]) == (
        text + "PPO KL penalty,0,5\n")  # a method the file lacks goes at the end


def test_clip_active_fraction_counts_the_samples_whose_gradient_is_zero():
    # w on both sides of [0.8, 1.2] with both signs of A: only w > 1.2 with A > 0 and w < 0.8 with
    # A < 0 have a flat clipped term (3 of 6); |w - 1| > 0.2 counts 5 of 6; swapping the signs, 2.
    w = torch.tensor([0.5, 1.5, 1.5, 1.5, 0.7, 1.1])
    A = torch.tensor([1.0, 1.0, 2.0, -1.0, -1.0, -1.0])
    old = torch.zeros(6)
    assert ppo.clip_active_fraction(torch.log(w), old, A, 0.2).item() == pytest.approx(3 / 6)
    assert ppo.clip_fraction(torch.log(w), old, 0.2).item() == pytest.approx(5 / 6)
    # what "active" means: the clipped surrogate has no gradient through exactly those samples
    log_probs = torch.log(w).requires_grad_()
    ppo.clipped_surrogate_loss(log_probs, old, A, 0.2).backward()
    zero_gradient = (log_probs.grad == 0).float().mean().item()
    assert zero_gradient == pytest.approx(ppo.clip_active_fraction(torch.log(w), old, A, 0.2).item())


def _flat_batch(seed=0, n_steps=64):
    """A flat torch batch of CartPole with its advantages and targets, and fresh networks."""
    config = ppo.Config(num_envs=4, n_steps=n_steps)
    with run_module.Run("ppo", "CartPole-v1", config, seed, num_envs=config.num_envs) as run:  # seeds torch
        policy, critic = run.make_policy(config.hidden), run.make_critic(config.hidden)
        batch = run.collector.segment(policy, config.n_steps, value_fn=critic)
    adv, targets = onpolicy.advantages_and_targets(batch, config.gamma, config.lam)
    return (policy, critic, batch.flatten().to_torch(),
            *(torch.as_tensor(x.reshape(-1), dtype=torch.float32) for x in (adv, targets)))


def _update(config, seed=0):
    """ppo_update on one fixed batch: the diagnostics and the actor's parameters afterwards."""
    policy, critic, data, adv, targets = _flat_batch(seed)
    optimizer = run_module.adam((policy, config.lr), (critic, config.lr))
    stats = ppo.ppo_update(policy, critic, optimizer, data, adv, targets, config, 1.0, torch.Generator().manual_seed(0))
    return stats, trust_region.flat_params(policy)


def test_entropy_coef_adds_minus_c2_times_the_mean_entropy_to_the_loss():
    policy, critic, data, adv, targets = _flat_batch()
    idx = torch.arange(len(data.rewards))
    with torch.no_grad():
        old = policy(data.obs)
        entropy = old.entropy().mean()
    losses = {c2: ppo.minibatch_loss(policy, critic, data, idx, adv, targets, old, ppo.Config(entropy_coef=c2), 1.0)[0]
              for c2 in (0.0, 0.1)}
    assert entropy > 0.5  # a near-uniform policy over two actions: the term is not negligible
    torch.testing.assert_close(losses[0.1] - losses[0.0], -0.1 * entropy)
    # and it changes the update
    _, without = _update(ppo.Config(epochs=2))
    _, with_bonus = _update(ppo.Config(epochs=2, entropy_coef=0.1))
    assert (without - with_bonus).abs().max() > 1e-4


def test_target_kl_stops_the_epochs_at_the_first_minibatch_that_went_too_far(monkeypatch):
    config = ppo.Config(epochs=4, minibatch_size=64)  # 256 steps: 4 minibatches per epoch
    stats, theta = _update(config)
    assert stats["gradient_steps"] == 16
    # the first minibatch is measured before any step (w = 1, approx KL 0), the second after one;
    # that second one ends the update: no later epoch measures another minibatch
    calls = []
    minibatch_loss = ppo.minibatch_loss
    monkeypatch.setattr(ppo, "minibatch_loss", lambda *args: calls.append(1) or minibatch_loss(*args))
    stats_stopped, theta_stopped = _update(dataclasses.replace(config, target_kl=1e-6))
    assert stats_stopped["gradient_steps"] == 1 and (theta - theta_stopped).abs().max() > 1e-4
    assert len(calls) == 2
    # a target that is never reached changes nothing
    stats_loose, theta_loose = _update(dataclasses.replace(config, target_kl=10.0))
    assert stats_loose == stats and torch.equal(theta_loose, theta)


def test_logged_diagnostics_are_means_over_the_last_epochs_minibatches(monkeypatch):
    recorded = []
    minibatch_loss = ppo.minibatch_loss

    def recording(*args):
        loss, stats = minibatch_loss(*args)
        recorded.append(stats)
        return loss, stats

    monkeypatch.setattr(ppo, "minibatch_loss", recording)
    stats, _ = _update(ppo.Config(epochs=3, minibatch_size=64))
    assert len(recorded) == 12
    last_epoch = recorded[-4:]
    for key in ("policy_loss", "value_loss", "approx_kl", "clip_fraction", "clip_active_fraction"):
        assert stats[key] == pytest.approx(np.mean([s[key] for s in last_epoch])), key
        # the last epoch, not all of them nor the last minibatch: those differ here
        assert stats[key] != pytest.approx(np.mean([s[key] for s in recorded])), key
        assert stats[key] != pytest.approx(recorded[-1][key]), key
    assert recorded[0]["approx_kl"] == pytest.approx(0.0, abs=1e-6) and stats["approx_kl"] > 0
    # measured before each step: the first minibatch has w = 1 everywhere, nothing outside the range
    assert recorded[0]["clip_fraction"] == 0.0 and stats["clip_fraction"] > 0
    assert 0 < stats["clip_active_fraction"] <= stats["clip_fraction"]
