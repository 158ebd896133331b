"""The skeleton every reference algorithm shares, so that an algorithm module holds only its update.

:class:`Run` is a context manager that sets up one training run and undoes what it changed::

    @dataclasses.dataclass
    class Config(RunConfig):          # total_steps, eval_every_steps, eval_episodes, stop_return, progress
        lr: float = 0.01
        ...

    def train(env_id, config=Config(), seed=0):
        with Run("vpg", env_id, config, seed, num_envs=config.num_envs) as run:
            policy = run.make_policy(config.hidden)
            optimizer = adam((policy, config.lr))
            while not run.done():
                batch = run.collector.episodes(policy, config.episodes_per_batch)
                ...                                   # the algorithm's update
                run.log({"policy_loss": ...}, policy, batch)   # + mean_return, episodes
            return policy, run.table()

Inside the ``with`` block torch runs single-threaded (the networks of this course are too small
to gain from threads) and draws from its global generator seeded with ``seed``; on exit the
thread count and the generator's state are what they were before, and the environments are
closed. The caller's random streams are never touched: two runs with the same seed give the same
history whatever ran before them.

The off-policy algorithms (DDPG, SVG) use a subclass, :class:`pgcourse.algos.offpolicy.OffPolicyRun`,
which steps one environment a transition at a time into a replay buffer, and the loop
:func:`pgcourse.algos.offpolicy.replay_loop` that calls the algorithm's ``update(batch)`` after
every step.

Evaluations happen inside :meth:`Run.log`, when the step count has passed the next multiple of
``eval_every_steps`` (see :class:`pgcourse.history.History`), so ``log`` must be called at least
that often.
"""

import contextlib
import dataclasses

import numpy as np
import torch

from pgcourse.history import History, PolicyEvaluation
from pgcourse.policies import ValueMLP, make_policy
from pgcourse.rollout import Collector, make_vec_env


@dataclasses.dataclass
class RunConfig:
    """The settings every algorithm's ``Config`` starts with."""

    total_steps: int = 100_000
    """Environment steps to train for (the run stops after the first batch that reaches it)."""
    eval_every_steps: int = 0
    """Evaluate the deterministic policy each time this many more environment steps have been
    taken, on fresh episodes every time (0: never)."""
    eval_episodes: int = 20
    """Episodes per evaluation (column ``eval_return``)."""
    stop_return: float | None = None
    """Stop as soon as an evaluation reaches this mean return (None: train to total_steps)."""
    progress: bool | None = None
    """Show a progress bar (None: only in interactive use)."""


@contextlib.contextmanager
def torch_scope(seed, num_threads=1):
    """Run a block with torch's global generator seeded with ``seed`` and ``num_threads`` threads;
    restore both on exit."""
    threads = torch.get_num_threads()
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        torch.set_num_threads(num_threads)
        try:
            yield
        finally:
            torch.set_num_threads(threads)


def adam(*groups):
    """One Adam optimiser over ``(module, lr)`` pairs, each module with its own step size."""
    return torch.optim.Adam([{"params": module.parameters(), "lr": lr} for module, lr in groups])


class Run:
    """One training run: scoped torch state, ``envs`` and ``collector``, the ``history``.

    ``name`` labels the progress bar; ``config`` is a :class:`RunConfig`; ``num_envs`` is N, the
    parallel copies of ``env_id`` the collector steps.
    """

    def __init__(self, name, env_id, config, seed, num_envs=1):
        self.name, self.env_id, self.config, self.seed = name, env_id, config, seed
        self.num_envs = num_envs

    def __enter__(self):
        self._stack = contextlib.ExitStack()
        try:
            self._stack.enter_context(torch_scope(self.seed))
            self.open_environments(self._stack)
            config = self.config
            evaluator = None
            if config.eval_every_steps:
                evaluator = self._stack.enter_context(
                    PolicyEvaluation(self.env_id, config.eval_episodes, self.seed))
            self.history = History(
                config.total_steps, evaluator, config.eval_every_steps, config.stop_return,
                desc=f"{self.name} {self.env_id}", progress_bar=config.progress,
            )
            self._stack.callback(self.history.bar.close)
        except BaseException:
            self._stack.close()
            raise
        return self

    def __exit__(self, *exc):
        self._stack.close()

    def open_environments(self, stack):
        """Make ``envs`` (N copies of ``env_id``) and their ``collector``; ``stack`` closes them.
        (:class:`pgcourse.algos.offpolicy.OffPolicyRun` makes one env and a replay buffer instead.)"""
        self.envs = make_vec_env(self.env_id, self.num_envs)
        stack.callback(self.envs.close)
        self.collector = Collector(self.envs, seed=self.seed)

    @property
    def steps(self):
        """Environment steps taken so far (the x-axis of a learning curve)."""
        return self.collector.total_steps

    def make_policy(self, hidden, **kwargs):
        """The policy network for the env's spaces (:func:`pgcourse.policies.make_policy`)."""
        return make_policy(self.envs.single_observation_space, self.envs.single_action_space,
                           hidden, **kwargs)

    def make_critic(self, hidden):
        """A value network V_phi for the env's observations."""
        return ValueMLP(self.envs.single_observation_space.shape[0], hidden)

    def done(self):
        """True once ``total_steps`` steps were taken or an evaluation reached ``stop_return``."""
        return self.history.done(self.steps)

    def log(self, row, policy, batch=None):
        """Record one row (``step`` is filled in) and evaluate ``policy`` when it is due.

        With the iteration's ``batch`` (a :class:`pgcourse.rollout.Batch`) the row also gets its
        episode statistics: ``mean_return``, the mean return of the episodes that finished in
        the batch (NaN if none did), and ``episodes``, how many there were.
        """
        if batch is not None:
            finished = batch.episode_returns
            row = {"mean_return": float(np.mean(finished)) if finished else np.nan,
                   **row, "episodes": len(finished)}
        return self.history.log({"step": self.steps, **row}, learner=policy)

    def table(self):
        """The history as a DataFrame: ``iteration``, ``step``, the row's columns, ``wall_time``,
        and ``eval_return`` where an evaluation was made."""
        return self.history.table()
