"""A gamma x lambda sweep of A2C with GAE on CartPole-v1, stored for Chapter 6's heat map.

Every cell of the grid trains ``pgcourse.algos.a2c`` with its default settings except ``gamma``
and ``lam``, for a fixed budget of environment steps, on seeds 0, 1, ...; the deterministic policy
is evaluated on 20 fresh episodes every K environment steps. One row per run is written to
``book/data/gae_sweep.csv``:

    gamma, lam, seed, total_steps, eval_every_steps,
    final_return   mean evaluation return over the last fifth of the budget (the heat map)
    best_return    best evaluation return
    train_return   mean return of the training episodes that finished in the last fifth
    wall_time      seconds of training (evaluations excluded)

    python benchmarks/gae_sweep.py [--seeds 5] [--steps 40000] [--jobs 1]

Runs are independent and seeded, so ``--jobs`` (processes) changes only how long it takes.
"""

import argparse
import itertools
import os
import pathlib
import time
from concurrent.futures import ProcessPoolExecutor

import pandas as pd

from pgcourse.algos import a2c
from pgcourse.progress import progress

OUT = pathlib.Path(__file__).resolve().parents[1] / "book" / "data" / "gae_sweep.csv"
GAMMAS = (0.9, 0.95, 0.98, 0.99, 0.995, 1.0)
LAMS = (0.0, 0.5, 0.8, 0.9, 0.95, 0.99, 1.0)
EVAL_EVERY_STEPS = 1024  # 8 iterations of the default 8 x 16 steps


def run(gamma, lam, seed, total_steps):
    """Train one cell of the grid on one seed; return its row of the table."""
    config = a2c.Config(gamma=gamma, lam=lam, total_steps=total_steps, eval_every_steps=EVAL_EVERY_STEPS)
    _, history = a2c.train("CartPole-v1", config, seed=seed)
    late = history[history["step"] >= 0.8 * total_steps]
    return {
        "gamma": gamma, "lam": lam, "seed": seed, "total_steps": total_steps,
        "eval_every_steps": EVAL_EVERY_STEPS,
        "final_return": late["eval_return"].mean(),
        "best_return": history["eval_return"].max(),
        "train_return": late["mean_return"].mean(),
        "wall_time": history["wall_time"].iloc[-1],
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--steps", type=int, default=40_000, help="budget of every run")
    parser.add_argument("--jobs", type=int, default=1, help="runs in parallel (processes)")
    parser.add_argument("--out", type=pathlib.Path, default=OUT)
    args = parser.parse_args()

    grid = list(itertools.product(GAMMAS, LAMS, range(args.seeds)))
    print(f"{len(grid)} runs of {args.steps} steps; load average {os.getloadavg()[0]:.1f} "
          f"on {os.cpu_count()} cores")
    start = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        futures = [pool.submit(run, gamma, lam, seed, args.steps) for gamma, lam, seed in grid]
        rows = [f.result() for f in progress(futures, total=len(futures), desc="gae sweep")]
    table = pd.DataFrame(rows).sort_values(["gamma", "lam", "seed"])
    args.out.parent.mkdir(parents=True, exist_ok=True)
    table.to_csv(args.out, index=False, float_format="%.6g")
    print(table.pivot_table(index="gamma", columns="lam", values="final_return").round(0))
    print(f"wrote {len(table)} rows to {args.out} in {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
