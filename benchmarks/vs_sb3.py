"""pgcourse next to Stable-Baselines3: time-to-solve CartPole-v1, and PPO on Pendulum-v1.

Protocol, the same for both libraries:

* CartPole-v1 is solved at the first evaluation whose mean return over 20 deterministic episodes
  is at least 475; Pendulum-v1 at the first with a mean of at least -250.
* Evaluations come about every ``--eval-every`` environment steps (at the first iteration or
  rollout boundary past each multiple), on fresh episodes every time, and their time is excluded
  from the clock: both sides keep their books with :class:`pgcourse.history.History` and
  evaluate with :class:`pgcourse.history.PolicyEvaluation` (the k-th evaluation of a run with
  seed s plays the same episodes whichever library trained the policy).
* One torch thread; the seeds are interleaved (seed 0 of every algorithm, then seed 1, ...) so
  that the load of a busy machine falls on both sides alike.
* pgcourse runs its algorithms' defaults; Stable-Baselines3 (and sb3-contrib for TRPO) runs the
  rl-baselines3-zoo hyperparameters for the environment, written out below.

    python benchmarks/vs_sb3.py cartpole [--seeds 10] [--first-seed 0] [--max-steps 100000]
    python benchmarks/vs_sb3.py pendulum [--seeds 10] [--max-steps 150000]
    ... [--csv benchmarks/vs_sb3_cartpole.csv]     (the per-seed results Chapter 8 tabulates)

Needs the ``bench`` extra (``pip install -e '.[bench]'``; ``make bench`` does it).
"""

import argparse
import dataclasses
import os
import time

import numpy as np
import pandas as pd
import torch

from pgcourse import algos
from pgcourse.history import History, PolicyEvaluation


def linear(start):
    """The zoo's ``lin_<start>``: a schedule from ``start`` down to 0 over the training budget."""
    return lambda progress_remaining: progress_remaining * start


# rl-baselines3-zoo, hyperparams/{ppo,a2c,trpo}.yml ("Tuned" entries), as constructor arguments.
ZOO = {
    ("ppo", "CartPole-v1"): dict(n_envs=8, n_timesteps=100_000, kwargs=dict(
        n_steps=32, batch_size=256, gae_lambda=0.8, gamma=0.98, n_epochs=20, ent_coef=0.0,
        learning_rate=linear(0.001), clip_range=linear(0.2))),
    ("a2c", "CartPole-v1"): dict(n_envs=8, n_timesteps=500_000, kwargs=dict(ent_coef=0.0)),
    ("trpo", "CartPole-v1"): dict(n_envs=2, n_timesteps=100_000, kwargs=dict(
        n_steps=512, batch_size=512, cg_damping=1e-3, gae_lambda=0.98, gamma=0.99,
        learning_rate=1e-3, n_critic_updates=20)),
    ("ppo", "Pendulum-v1"): dict(n_envs=4, n_timesteps=100_000, kwargs=dict(
        n_steps=1024, gae_lambda=0.95, gamma=0.9, n_epochs=10, ent_coef=0.0, learning_rate=1e-3,
        clip_range=0.2, use_sde=True, sde_sample_freq=4)),
}
TARGET = {"CartPole-v1": 475.0, "Pendulum-v1": -250.0}
EVAL_EPISODES = 20


def first_solve(history, env_id):
    """(steps, seconds) of the first evaluation >= target in a history table, or (None, seconds trained)."""
    hits = history[history["eval_return"] >= TARGET[env_id]] if "eval_return" in history else history[:0]
    if len(hits):
        return int(hits["step"].iloc[0]), float(hits["wall_time"].iloc[0])
    return None, float(history["wall_time"].iloc[-1])


def run_pgcourse(name, env_id, seed, max_steps, eval_every_steps):
    """(steps, seconds) of the first evaluation >= target, or (None, seconds trained)."""
    module = algos.get(name)
    config = module.default_config(env_id) if hasattr(module, "default_config") else module.Config()
    config = dataclasses.replace(config, total_steps=max_steps, eval_every_steps=eval_every_steps,
                                 eval_episodes=EVAL_EPISODES, stop_return=TARGET[env_id], progress=False)
    _, history = module.train(env_id, config, seed=seed)
    return first_solve(history, env_id)


def run_sb3(name, env_id, seed, max_steps, eval_every_steps):
    """The same for Stable-Baselines3 with the zoo's settings."""
    from stable_baselines3 import A2C, PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env as sb3_vec_env
    from sb3_contrib import TRPO

    zoo = ZOO[(name, env_id)]
    cls = {"ppo": PPO, "a2c": A2C, "trpo": TRPO}[name]
    env = sb3_vec_env(env_id, n_envs=zoo["n_envs"], seed=seed)
    model = cls("MlpPolicy", env, seed=seed, device="cpu", verbose=0, **zoo["kwargs"])

    def policy(obs):  # what pgcourse.rollout.evaluate calls: observations -> deterministic actions
        return torch.as_tensor(model.predict(obs.numpy(), deterministic=True)[0])

    with PolicyEvaluation(env_id, EVAL_EPISODES, seed) as evaluation:
        history = History(max_steps, evaluation, eval_every_steps, stop_return=TARGET[env_id],
                          progress_bar=False)

        class Evaluate(BaseCallback):
            """Log (and evaluate when due) at rollout boundaries, after each update, as pgcourse
            logs after each iteration; stop once an evaluation reaches the target."""

            def _on_training_start(self):
                history.start()

            def _log(self):
                if self.num_timesteps > history.steps:
                    history.log({"step": self.num_timesteps}, learner=policy)

            def _on_rollout_start(self):
                self._log()

            def _on_training_end(self):  # the last update is evaluated too
                if not history.done(self.num_timesteps):
                    self._log()

            def _on_step(self):
                return not history.done(self.num_timesteps)

        model.learn(total_timesteps=max(zoo["n_timesteps"], max_steps), callback=Evaluate())
        env.close()
        return first_solve(history.table(), env_id)


def summary(label, results, reference=None):
    solved = [(s, t) for s, t in results if s is not None]
    line = f"{label:<22} solved {len(solved):>2}/{len(results)}"
    if solved:
        steps, seconds = np.array(solved, dtype=float).T
        line += f"   median steps {np.median(steps):>7.0f}   median seconds {np.median(seconds):>6.1f}"
        if reference is not None:
            line += f"   ratio {np.median(seconds) / reference:.2f}"
        return line, float(np.median(seconds))
    return line, None


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("task", choices=["cartpole", "pendulum"])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--max-steps", type=int)
    parser.add_argument("--eval-every", type=int, help="environment steps between evaluations")
    parser.add_argument("--only", nargs="*", help="run only these columns, e.g. pgcourse-ppo sb3-ppo")
    parser.add_argument("--csv", help="also write the per-seed results here (Chapter 8 reads "
                        "benchmarks/vs_sb3_cartpole.csv and benchmarks/vs_sb3_pendulum.csv)")
    args = parser.parse_args()
    torch.set_num_threads(1)

    if args.task == "cartpole":
        env_id, max_steps, eval_every = "CartPole-v1", args.max_steps or 100_000, args.eval_every or 1000
        runs = [("pgcourse", "ppo"), ("sb3", "ppo"), ("pgcourse", "a2c"), ("sb3", "a2c"),
                ("pgcourse", "trpo"), ("sb3", "trpo"), ("pgcourse", "vpg")]
    else:
        env_id, max_steps, eval_every = "Pendulum-v1", args.max_steps or 150_000, args.eval_every or 2000
        runs = [("pgcourse", "ppo"), ("sb3", "ppo")]
    runs = [r for r in runs if not args.only or f"{r[0]}-{r[1]}" in args.only]
    print(f"{env_id}: target {TARGET[env_id]:g}, evaluations every ~{eval_every} steps, budget {max_steps} steps")
    print(f"load average before: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    results = {r: [] for r in runs}
    print(f"{'seed':>4}  " + "  ".join(f"{lib + '-' + name:>18}" for lib, name in runs))
    start = time.perf_counter()
    for seed in seeds:
        cells = []
        for lib, name in runs:
            fn = run_pgcourse if lib == "pgcourse" else run_sb3
            steps, seconds = fn(name, env_id, seed, max_steps, eval_every)
            results[(lib, name)].append((steps, seconds))
            cells.append(f"{(str(steps) if steps else 'never'):>8} {seconds:>7.1f}s")
        print(f"{seed:>4}  " + "  ".join(f"{c:>18}" for c in cells), flush=True)

    print("\nsteps and training seconds to the first solving evaluation; medians over solved seeds")
    medians = {}
    for lib, name in sorted(runs, key=lambda r: (r[1], r[0] != "sb3")):
        line, medians[(lib, name)] = summary(f"{lib} {name}", results[(lib, name)],
                                              medians.get(("sb3", name)) if lib == "pgcourse" else None)
        print(line)
    print(f"total {time.perf_counter() - start:.0f} s; load average after: {os.getloadavg()[0]:.1f}")
    if args.csv:
        rows = [dict(library=lib, algorithm=name, env=env_id, seed=seed, steps=steps, seconds=seconds)
                for (lib, name), res in results.items() for seed, (steps, seconds) in zip(seeds, res)]
        pd.DataFrame(rows).to_csv(args.csv, index=False, float_format="%.4g")
        print(f"wrote {args.csv}")


if __name__ == "__main__":
    main()
