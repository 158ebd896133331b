"""The shared loop of the learning-curve scripts: every method on the same seeds, one CSV.

The CSV has one row per training iteration: method, seed, step, mean_return, wall_time.
:func:`check` re-runs one seed of every method and compares it with the CSV; the chapters that
plot a CSV call it, and so does ``tests/test_caches.py``.
"""

import argparse

import numpy as np
import pandas as pd

COLUMNS = ["method", "seed", "step", "mean_return", "wall_time"]


def curve(method, module, settings, seed, steps):
    """One training run's rows of the CSV."""
    config = module.Config(total_steps=steps, **settings)
    _, history = module.train("CartPole-v1", config, seed=seed)
    return history[["step", "mean_return", "wall_time"]].assign(method=method, seed=seed)[COLUMNS]


def run(methods, out, description, default_steps):
    """Train each ``(module, settings)`` of ``methods`` on CartPole-v1 for every seed; write ``out``."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--steps", type=int, default=default_steps)
    args = parser.parse_args()
    width = max(map(len, methods))
    frames = []
    for method, (module, settings) in methods.items():
        for seed in range(args.seeds):
            frames.append(curve(method, module, settings, seed, args.steps))
            last = frames[-1]["mean_return"].iloc[-5:].mean()
            print(f"{method:{width}s} seed {seed}: final mean return {last:6.1f}", flush=True)
    pd.concat(frames).to_csv(out, index=False, float_format="%.10g")
    print(f"wrote {out}")


def check(methods, csv, steps, seed=0):
    """Re-run ``seed`` of every method and compare with the stored ``csv``; raise if they differ.

    Returns a table with, per method, the number of iterations and the final mean return, live
    and stored. Wall times are not compared (they depend on the machine and its load).
    """
    stored = pd.read_csv(csv)
    rows = []
    for method, (module, settings) in methods.items():
        fresh = curve(method, module, settings, seed, steps)
        cached = stored[(stored["method"] == method) & (stored["seed"] == seed)]
        same = len(cached) == len(fresh) and np.allclose(
            cached[["step", "mean_return"]].to_numpy(float), fresh[["step", "mean_return"]].to_numpy(float),
            rtol=1e-9, atol=0)
        if not same:
            raise RuntimeError(f"{csv.name} is out of date for {method!r} (seed {seed}): "
                               f"rerun python benchmarks/{csv.stem}.py")
        rows.append({"method": method, "iterations": len(fresh),
                     "final mean return (live)": fresh["mean_return"].iloc[-1],
                     "final mean return (stored)": cached["mean_return"].iloc[-1]})
    return pd.DataFrame(rows).set_index("method")
