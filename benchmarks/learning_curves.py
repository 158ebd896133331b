"""The shared loop of the learning-curve scripts: every method on the same seeds, one CSV.

The CSV has one row per training iteration: method, seed, step, mean_return, wall_time.
:func:`check` re-runs one seed of every method and compares it with the CSV; the chapters that
plot a CSV call it, and so does ``tests/test_caches.py``.
"""

import argparse

import pandas as pd

from pgcourse.reproduce import check_rerun, record_numerics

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
    record_numerics(out)
    print(f"wrote {out}")


def check(methods, csv, steps, seed=0):
    """Re-run ``seed`` of every method and compare with the stored ``csv``; raise if it is out of date.

    Returns a table with, per method, the number of iterations and the final mean return, live
    and stored, and how they matched (``pgcourse.reproduce.check_rerun``: exactly on the machine
    that wrote the file, within the stored seeds' spread on one that rounds differently). Wall
    times are not compared (they depend on the machine and its load).
    """
    stored = pd.read_csv(csv)
    rows = []
    for method, (module, settings) in methods.items():
        fresh = curve(method, module, settings, seed, steps)
        runs = stored[stored["method"] == method]
        cached = runs[runs["seed"] == seed]
        match = check_rerun(csv, f"{method!r} (seed {seed})", fresh, runs, seed, ["step", "mean_return"],
                            rerun=f"python benchmarks/{csv.stem}.py", rtol=1e-9)
        rows.append({"method": method, "iterations": len(fresh),
                     "final mean return (live)": fresh["mean_return"].iloc[-1],
                     "final mean return (stored)": cached["mean_return"].iloc[-1], "match": match})
    return pd.DataFrame(rows).set_index("method")
