"""A gamma x lambda sweep of GAE on whole episodes of CartPole-v1, stored for Chapter 6's heat map.

Every cell of the grid trains ``pgcourse.algos.vpg`` (batches of whole episodes, advantages by
GAE(gamma, lam) with the fitted value function) with its default settings except ``gamma`` and
``lam``, for a fixed budget of environment steps, on seeds 0, 1, ...  Whole episodes matter:
A2C's short segments bootstrap at their end, which caps every look-ahead at the segment length
whatever lambda is, and hides the trade-off the sweep is meant to show. One row per run is
written to ``book/data/gae_sweep.csv``:

    gamma, lam, seed, total_steps,
    final_return   mean return of the training episodes in the last fifth of the budget (the heat map)
    mean_return    mean return of all training episodes (area under the learning curve)
    wall_time      seconds of training

    python benchmarks/gae_sweep.py [--seeds 8] [--steps 30000] [--jobs 1]

Runs are independent and seeded, so ``--jobs`` (processes) changes only how long it takes.
Chapter 6 re-runs two cells on seed 0 with :func:`run` and checks them against the file.
"""

import argparse
import itertools
import os
import pathlib
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pandas as pd

from pgcourse.algos import vpg
from pgcourse.progress import progress
from pgcourse.reproduce import check_rerun, record_numerics

OUT = pathlib.Path(__file__).resolve().parents[1] / "book" / "data" / "gae_sweep.csv"
GAMMAS = (0.95, 0.98, 0.99, 1.0)
LAMS = (0.0, 0.5, 0.8, 0.9, 0.95, 0.98, 0.99, 1.0)
SEEDS, STEPS = 8, 30_000


def run(gamma, lam, seed, total_steps=STEPS):
    """Train one cell of the grid on one seed; return its row of the table."""
    _, history = vpg.train("CartPole-v1", vpg.Config(gamma=gamma, lam=lam, total_steps=total_steps), seed=seed)
    late = history["step"] >= 0.8 * total_steps
    # weight each batch by its number of episodes: the mean over episodes, not over batches
    episodes = history["episodes"].to_numpy()
    returns = history["mean_return"].to_numpy()
    return {
        "gamma": gamma, "lam": lam, "seed": seed, "total_steps": total_steps,
        "final_return": np.average(returns[late], weights=episodes[late]),
        "mean_return": np.average(returns, weights=episodes),
        "wall_time": history["wall_time"].iloc[-1],
    }


def check(cells=((0.99, 0.0), (0.99, 0.98)), seed=0, csv=OUT):
    """Re-run ``cells`` (gamma, lam) on ``seed`` and compare with the CSV; raise if it is out of date.

    On the machine that wrote the file the numbers must agree; on one that rounds differently the
    live run must fall within the stored seeds' spread (``pgcourse.reproduce.check_rerun``).
    """
    stored = pd.read_csv(csv)
    rows = []
    for gamma, lam in cells:
        live = run(gamma, lam, seed, int(stored["total_steps"].iloc[0]))
        cell = stored[(stored["gamma"] == gamma) & (stored["lam"] == lam)]
        match = check_rerun(csv, f"gamma={gamma}, lam={lam} (seed {seed})", pd.DataFrame([live]), cell, seed,
                            ["mean_return", "final_return"], rerun="python benchmarks/gae_sweep.py")
        rows.append({"gamma": gamma, "lam": lam, "final return (live)": live["final_return"],
                     "final return (stored)": cell.loc[cell["seed"] == seed, "final_return"].item(),
                     "match": match})
    return pd.DataFrame(rows)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=SEEDS)
    parser.add_argument("--steps", type=int, default=STEPS, help="budget of every run")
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
    table.to_csv(args.out, index=False, float_format="%.10g")
    record_numerics(args.out)
    print(table.pivot_table(index="gamma", columns="lam", values="final_return").round(0))
    print(f"wrote {len(table)} rows to {args.out} in {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
