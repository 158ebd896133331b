"""Learning curves of the four direct-policy-search methods on CartPole-v1 (linear policy).

    python benchmarks/dps_curves.py [--seeds 10] [--max-steps 60000]

Runs ``pgcourse.dps.train_cartpole`` for every method in ``pgcourse.dps.DPS_METHODS`` and
seeds 0, 1, ..., and writes all histories to ``benchmarks/dps_curves.csv`` (one row per
iteration, with ``method`` and ``seed`` columns).  Chapter 1 plots this file and re-runs
seed 0 of every method to check that the file is up to date.
"""

import argparse
import pathlib
import time

import numpy as np
import pandas as pd

from pgcourse import dps

OUT = pathlib.Path(__file__).with_name("dps_curves.csv")


def check(seed=0, csv=OUT):
    """Re-run ``seed`` of every method and compare with the CSV; raise if it is out of date."""
    curves = pd.read_csv(csv)
    for method in dps.DPS_METHODS:
        _, history = dps.train_cartpole(method, seed=seed)
        cached = curves[(curves.method == method) & (curves.seed == seed)].dropna(axis=1, how="all")
        fresh = history.drop(columns="wall_time")
        same = len(cached) == len(fresh) and np.allclose(
            cached[fresh.columns].to_numpy(float), fresh.to_numpy(float), equal_nan=True)
        if not same:
            raise RuntimeError(f"{csv.name} is out of date for {method}: rerun python benchmarks/dps_curves.py")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--max-steps", type=int, default=60_000)
    args = parser.parse_args()
    frames = []
    for method in dps.DPS_METHODS:
        start = time.perf_counter()
        for seed in range(args.seeds):
            _, history = dps.train_cartpole(method, seed=seed, max_steps=args.max_steps)
            frames.append(history.assign(method=method, seed=seed))
        final = [f.eval_objective.iloc[-1] for f in frames[-args.seeds:]]
        print(f"{method:>14}: {time.perf_counter() - start:5.1f} s, "
              f"final evaluation {sum(final) / len(final):.1f} (mean over seeds)")
    table = pd.concat(frames, ignore_index=True)
    columns = ["method", "seed"] + [c for c in table.columns if c not in ("method", "seed")]
    table[columns].to_csv(OUT, index=False)
    print(f"wrote {len(table)} rows to {OUT}")


if __name__ == "__main__":
    main()
