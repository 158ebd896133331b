"""The training skeleton (pgcourse.algos.run) and its bookkeeping (pgcourse.history): evaluations
on fresh episodes spaced by steps, a clock that excludes them, and no side effects on the caller."""

import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
import torch

from pgcourse import history as history_module
from pgcourse.algos import a2c, reinforce, vpg
from pgcourse.algos import run as run_module
from pgcourse.algos.run import Run, RunConfig
from pgcourse.history import History, PolicyEvaluation, evaluation_seed
from pgcourse.policies import CategoricalMLP


def test_evaluations_are_spaced_by_steps_not_rows():
    made = []
    history = History(total_steps=10_000, evaluate=lambda learner, k: made.append(k) or 10.0 * k,
                      eval_every_steps=1_000)
    for step in (300, 900, 1_000, 1_200, 3_500, 3_900, 4_000):
        history.log({"step": step})
    table = history.table()
    # due at 1000, 2000, 3000, 4000: one evaluation at the first row past each due step, and one
    # only at 3500 although it passed both 2000 and 3000
    assert table["eval_return"].notna().tolist() == [False, False, True, False, True, False, True]
    assert made == [0, 1, 2]
    assert table["eval_return"].dropna().tolist() == [0.0, 10.0, 20.0]
    assert table["iteration"].tolist() == list(range(1, 8))


def test_stop_return_and_budget():
    history = History(total_steps=5_000, evaluate=lambda learner, k: 100.0 * k, eval_every_steps=100,
                      stop_return=150)
    history.log({"step": 100})
    assert not history.done()
    history.log({"step": 200})  # evaluation k = 1 gives 100 < 150
    assert not history.done()
    history.log({"step": 300})  # k = 2 gives 200 >= 150
    assert history.done()
    assert History(total_steps=50).done(steps=50) and not History(total_steps=50).done(steps=49)
    assert not History(total_steps=None).done(steps=10**9)


def test_training_clock_excludes_evaluations(monkeypatch):
    """A fake clock: training advances it by 1 per row, each evaluation by 100."""
    now = [0.0]
    monkeypatch.setattr(history_module.time, "perf_counter", lambda: now[0])

    def evaluate(learner, k):
        now[0] += 100.0
        return 0.0

    history = History(total_steps=10, evaluate=evaluate, eval_every_steps=1)
    now[0] = 50.0  # set-up before the loop does not count
    while not history.done():
        now[0] += 1.0
        history.log({"step": history.steps + 1})
    assert history.table()["wall_time"].tolist() == [float(i) for i in range(1, 11)]


def test_evaluation_uses_fresh_episodes_each_time():
    seeds = {evaluation_seed(seed, k) for seed in range(5) for k in range(50)}
    assert len(seeds) == 250
    torch.manual_seed(0)
    policy = CategoricalMLP(4, 2, (8,))  # untrained: episodes of different lengths
    with PolicyEvaluation("CartPole-v1", n_episodes=3, seed=0) as evaluator:
        first_obs = []
        for k in range(3):
            obs, _ = evaluator.envs.reset(seed=evaluation_seed(0, k))
            first_obs.append(obs)
        returns = [evaluator(policy, k) for k in range(6)]
        again = [evaluator(policy, k) for k in range(6)]
    assert not np.allclose(first_obs[0], first_obs[1]) and not np.allclose(first_obs[1], first_obs[2])
    assert len(set(returns)) > 1, "every evaluation ran the same episodes"
    assert returns == again, "evaluation k must be reproducible"


@pytest.mark.parametrize("module", [reinforce, vpg, a2c])
def test_train_leaves_torch_as_it_found_it(module):
    torch.set_num_threads(2)
    torch.manual_seed(123)
    expected = torch.rand(3)
    torch.manual_seed(123)
    config = module.Config(total_steps=300, eval_every_steps=200, eval_episodes=2)
    _, h1 = module.train("CartPole-v1", config, seed=4)
    assert torch.get_num_threads() == 2
    torch.testing.assert_close(torch.rand(3), expected)  # the global generator is untouched
    torch.manual_seed(999)  # another global state: the same seed must give the same run
    _, h2 = module.train("CartPole-v1", config, seed=4)
    np.testing.assert_array_equal(h1["mean_return"], h2["mean_return"])
    np.testing.assert_array_equal(h1["eval_return"], h2["eval_return"])


def test_run_closes_its_envs_and_restores_state_on_error(monkeypatch):
    closed = []

    def make_vec_env(env_id, num_envs):
        envs = gym.make_vec(env_id, num_envs=num_envs)
        envs.close = lambda: closed.append(env_id)
        return envs

    monkeypatch.setattr(run_module, "make_vec_env", make_vec_env)
    torch.set_num_threads(2)
    with pytest.raises(RuntimeError, match="boom"):
        with Run("test", "CartPole-v1", RunConfig(eval_every_steps=10, eval_episodes=2), seed=0) as run:
            assert torch.get_num_threads() == 1
            raise RuntimeError("boom")
    assert torch.get_num_threads() == 2
    assert closed == ["CartPole-v1"]


def test_importing_the_package_changes_no_torch_default():
    code = ("import torch; before = torch.distributions.Distribution._validate_args; "
            "import pgcourse.policies, pgcourse.algos.a2c, pgcourse.baselines, pgcourse.score; "
            "print(before == torch.distributions.Distribution._validate_args)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "True"


def test_policies_still_skip_validation_for_themselves():
    from pgcourse.policies import CategoricalMLP, GaussianMLP

    assert CategoricalMLP(3, 2, (4,))(torch.zeros(1, 3))._validate_args is False
    dist = GaussianMLP(3, 2, (4,))(torch.zeros(1, 3))
    assert dist._validate_args is False and dist.base_dist._validate_args is False


def test_every_algorithm_config_has_the_shared_fields():
    for module in (reinforce, vpg, a2c):
        config = module.Config()
        assert isinstance(config, RunConfig)
        assert config.eval_every_steps == 0 and not hasattr(config, "eval_every")


def test_log_takes_the_episode_statistics_of_the_batch():
    from pgcourse.rollout import Batch

    def batch(returns, lengths):
        empty = np.zeros(0)
        return Batch(obs=empty, actions=empty, rewards=empty, terminated=empty, truncated=empty,
                     log_probs=empty, next_obs=empty, episode_returns=returns, episode_lengths=lengths)

    with Run("test", "CartPole-v1", RunConfig(total_steps=10), seed=0) as run:
        run.log({"loss": 1.0}, None, batch([10.0, 30.0], [12, 40]))
        run.log({"loss": 2.0}, None, batch([], []))  # no episode finished in this batch
        run.log({"loss": 3.0}, None)  # a loop without batches (off-policy) logs no episode columns
        table = run.table()
    assert table["mean_return"].iloc[0] == 20.0 and table["episodes"].iloc[0] == 2
    assert np.isnan(table["mean_return"].iloc[1]) and table["episodes"].iloc[1] == 0
    assert np.isnan(table["mean_return"].iloc[2]) and table["loss"].tolist() == [1.0, 2.0, 3.0]
    assert list(table.columns[:4]) == ["iteration", "step", "mean_return", "loss"]


def test_every_on_policy_module_has_one_shape():
    import inspect

    from pgcourse import algos

    for name in ("reinforce", "vpg", "a2c", "trpo", "ppo"):
        module = algos.get(name)
        signature = inspect.signature(module.train)
        assert list(signature.parameters) == ["env_id", "config", "seed"], name
        assert isinstance(signature.parameters["config"].default, module.Config), name
        assert signature.parameters["seed"].default == 0 and module.DEFAULT_ENV == "CartPole-v1", name
