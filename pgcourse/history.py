"""The bookkeeping every training loop shares: one row per iteration, a training clock that stops
during evaluations, evaluations spaced by environment steps, and a progress bar.

A loop reads::

    history = History(total_steps, evaluate=evaluator, eval_every_steps=1_000, stop_return=475)
    while not history.done():
        ...                                          # collect experience, update the learner
        history.log({"step": steps_so_far, "mean_return": ...}, learner=policy)
    table = history.table()                          # a pandas DataFrame

``history.log`` adds ``iteration`` (1, 2, ...) and ``wall_time`` (seconds since the loop's first
call of ``done()``, evaluations excluded) to the row, and, whenever ``step`` has passed the next multiple of
``eval_every_steps``, the column ``eval_column`` = ``evaluate(learner, k)`` for the k-th
evaluation (k = 0, 1, ...). Each evaluation is a new test: :class:`PolicyEvaluation` draws fresh
episodes for every k, so a run that stops at the first evaluation above ``stop_return`` has passed
one test, not the best of many repeats of the same one.
"""

import contextlib
import time

import numpy as np
import pandas as pd

from pgcourse.progress import progress


class History:
    """Rows of a training run, its training clock, its evaluations and its stopping rule.

    total_steps : the step budget (``done()`` is true once a row's ``step`` reaches it; None: no
        budget) and the length of the progress bar.
    evaluate : ``evaluate(learner, k) -> float``, the k-th evaluation of the learner (None: never).
    eval_every_steps : evaluate when ``step`` reaches 1, 2, 3, ... times this (0: never).
    stop_return : ``done()`` is true once an evaluation reaches it (None: never).
    eval_column : the name of the evaluation column.
    """

    def __init__(self, total_steps=None, evaluate=None, eval_every_steps=0, stop_return=None,
                 eval_column="eval_return", desc=None, progress_bar=None):
        self.total_steps = total_steps
        self.evaluate = evaluate if eval_every_steps else None
        self.eval_every_steps = eval_every_steps
        self.stop_return = stop_return
        self.eval_column = eval_column
        self.bar = progress(total=total_steps, desc=desc, enabled=progress_bar)
        self.rows = []
        self.evaluations = 0  # evaluations made so far: k of the next one
        self._next_eval = eval_every_steps
        self.reached_stop_return = False
        self._paused = 0.0
        self._start = None  # the clock starts at the top of the training loop (see done())

    @property
    def wall_time(self):
        """Seconds of training so far: since the first call of :meth:`done` (or :meth:`log`),
        minus the time spent evaluating."""
        if self._start is None:
            self._start = time.perf_counter()
        return time.perf_counter() - self._start - self._paused

    def start(self):
        """Start the training clock now (otherwise the first :meth:`done` or :meth:`log` does)."""
        self._start = time.perf_counter()

    @contextlib.contextmanager
    def paused(self):
        """Stop the training clock for the duration of a ``with`` block (evaluations use it)."""
        start = time.perf_counter()
        try:
            yield
        finally:
            self._paused += time.perf_counter() - start

    def log(self, row, learner=None):
        """Record one iteration (a dict with at least ``step``); evaluate ``learner`` when due.

        Returns the row as recorded (a dict the caller may still add columns to).
        """
        row = {"iteration": len(self.rows) + 1, **row, "wall_time": self.wall_time}
        if self.evaluate is not None and row["step"] >= self._next_eval:
            with self.paused():
                row[self.eval_column] = float(self.evaluate(learner, self.evaluations))
            self.evaluations += 1
            # one evaluation however many multiples of eval_every_steps the step passed
            self._next_eval = (row["step"] // self.eval_every_steps + 1) * self.eval_every_steps
            if self.stop_return is not None and row[self.eval_column] >= self.stop_return:
                self.reached_stop_return = True
        self.rows.append(row)
        self.bar.update(row["step"] - self.bar.n)
        return row

    @property
    def steps(self):
        """``step`` of the last row (0 before the first)."""
        return self.rows[-1]["step"] if self.rows else 0

    def done(self, steps=None):
        """True once ``steps`` (default: ``step`` of the last row) reached ``total_steps``, or an
        evaluation reached ``stop_return``."""
        if self._start is None:  # the loop starts: so does the training clock
            self._start = time.perf_counter()
        steps = self.steps if steps is None else steps
        budget_spent = self.total_steps is not None and steps >= self.total_steps
        return budget_spent or self.reached_stop_return

    def table(self):
        """The rows as a DataFrame (closes the progress bar)."""
        self.bar.close()
        return pd.DataFrame(self.rows)


def evaluation_seed(seed, k):
    """The environment seed of evaluation ``k`` of a run with seed ``seed``.

    Drawn from numpy's SeedSequence of (seed, k): a different set of episodes for every k and
    every run, far (with overwhelming probability) from the small seeds training envs get.
    """
    return int(np.random.SeedSequence([seed, k]).generate_state(1, np.uint32)[0])


class PolicyEvaluation:
    """``evaluate(policy, k)``: the mean return of the deterministic policy on ``n_episodes`` fresh
    episodes of ``env_id``, one per sub-environment, seeded with :func:`evaluation_seed`.

    Owns its vector env (``close()`` it, or use it as a context manager).
    """

    def __init__(self, env_id, n_episodes, seed):
        from pgcourse.rollout import make_vec_env  # rollout imports torch; History need not

        self.envs = make_vec_env(env_id, n_episodes)
        self.n_episodes = n_episodes
        self.seed = seed

    def __call__(self, policy, k):
        from pgcourse.rollout import evaluate

        return evaluate(self.envs, policy, self.n_episodes, seed=evaluation_seed(self.seed, k))

    def close(self):
        self.envs.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
