"""The bookkeeping every training loop shares: the history table, evaluations, the progress bar."""

import pandas as pd

from pgcourse.progress import progress
from pgcourse.rollout import evaluate, make_vec_env


class History:
    """One row per iteration of a training run, with the evaluations its config asks for.

    ``config`` needs ``total_steps``, ``eval_every`` (evaluate every this many iterations, 0 for
    never), ``eval_episodes``, ``stop_return`` (stop once an evaluation reaches it, or None) and
    ``progress``.  A training loop reads::

        history = History("vpg", env_id, config, seed)
        while not history.done(collector.total_steps):
            ...                                   # collect a batch, update the policy
            history.log(policy, {"step": collector.total_steps, "mean_return": ..., ...})
        return policy, history.table()
    """

    def __init__(self, name, env_id, config, seed):
        self.config = config
        self.eval_seed = 10_000 * (seed + 1)  # evaluation episodes the training run never sees
        self.evaluations = 0
        self.eval_envs = make_vec_env(env_id, config.eval_episodes) if config.eval_every else None
        self.bar = progress(total=config.total_steps, desc=f"{name} {env_id}", enabled=config.progress)
        self.rows = []
        self.reached_stop_return = False

    def log(self, policy, row):
        """Record one iteration (a dict with at least ``step``); evaluate ``policy`` when it's due."""
        row = {"iteration": len(self.rows) + 1, **row}
        if self.config.eval_every and row["iteration"] % self.config.eval_every == 0:
            # Fresh episodes every time (seeded by the run's seed and the evaluation's index): the
            # same episodes each time would let the first lucky crossing of stop_return count.
            seed = self.eval_seed + 100 * self.evaluations
            self.evaluations += 1
            row["eval_return"] = evaluate(self.eval_envs, policy, self.config.eval_episodes, seed=seed)
            stop = self.config.stop_return
            self.reached_stop_return = stop is not None and row["eval_return"] >= stop
        self.rows.append(row)
        self.bar.update(row["step"] - self.bar.n)

    def done(self, steps):
        """True once ``steps`` reached ``total_steps`` or an evaluation reached ``stop_return``."""
        return steps >= self.config.total_steps or self.reached_stop_return

    def table(self):
        """The history as a DataFrame; closes the progress bar and the evaluation envs."""
        self.bar.close()
        if self.eval_envs is not None:
            self.eval_envs.close()
        return pd.DataFrame(self.rows)
