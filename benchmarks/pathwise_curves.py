r"""Learning curves of Chapters 9 and 10: pathwise learners on Pendulum-v1 and on the point mass.

    python benchmarks/pathwise_curves.py [--seeds 5] [--steps 20000] [--seed-list 0 1] [--out FILE]
                                         [--methods Pendulum-v1:ddpg pgcourse/PointMass-v0:svginf ...]

Pendulum-v1: DDPG, SVG(0) and SVG(1) with their defaults (Chapter 9), and TD3 and SAC, whose
curves Chapter 10 reads from their own file, with DDPG's again on as many seeds::

    python benchmarks/pathwise_curves.py --methods Pendulum-v1:td3 Pendulum-v1:sac Pendulum-v1:ddpg \
        --steps 10000 --out benchmarks/td3_sac_curves.csv

pgcourse/PointMass-v0: SVG(inf), DDPG and A2C (the score-function learner of Chapter 5), the
last two with a discount of 0.99.  Every run is evaluated every 1,000 environment steps (A2C: 1,024) on 10 fresh episodes of its
deterministic policy (``pgcourse.history.PolicyEvaluation``: evaluation k of seed s uses
``evaluation_seed(s, k)``);
writes ``benchmarks/pathwise_curves.csv`` with one row per evaluation: env, method, seed, step,
eval_return, wall_time.  Chapter 9 plots it and reruns a prefix of seed 0 of each method.
With ``--methods ENV:METHOD ...`` only those runs are made, and their rows replace the same
(env, method) rows of ``--out`` if it exists, the others are kept.
"""

import argparse
import pathlib

import pandas as pd

import pgcourse  # noqa: F401
from pgcourse.algos import a2c, ddpg, sac, svg0, svg1, svginf, td3
from pgcourse.reproduce import refresh_numerics

OUT = pathlib.Path(__file__).with_name("pathwise_curves.csv")
EVAL_EPISODES = 10
CHAPTER_10_ONLY = ("td3", "sac")  # run only with --methods, into Chapter 10's file


def configs(steps):
    """(env, method) -> (train function, config); evaluations every 1,000 steps (A2C: 1,024)."""
    common = dict(total_steps=steps, eval_every_steps=1_000, eval_episodes=EVAL_EPISODES, progress=False)
    return {
        ("Pendulum-v1", "ddpg"): (ddpg.train, ddpg.Config(**common)),
        ("Pendulum-v1", "svg0"): (svg0.train, svg0.Config(**common)),
        ("Pendulum-v1", "svg1"): (svg1.train, svg1.Config(**common)),
        ("Pendulum-v1", "td3"): (td3.train, td3.Config(**common)),
        ("Pendulum-v1", "sac"): (sac.train, sac.Config(**common)),
        # 4 episodes of 100 steps per iteration: evaluations at 1,200, 2,000, 3,200, 4,000, ...
        ("pgcourse/PointMass-v0", "svginf"): (svginf.train, svginf.Config(**common)),
        ("pgcourse/PointMass-v0", "ddpg"): (ddpg.train, ddpg.Config(warmup_steps=500, **common)),
        # 8 x 16 = 128 steps per iteration: every 8 iterations is 1,024 steps
        ("pgcourse/PointMass-v0", "a2c"): (a2c.train, a2c.Config(**{**common, "eval_every_steps": 1024})),
    }


def run_one(env, method, seed, steps):
    """The evaluation rows of one run, as a DataFrame."""
    train, config = configs(steps)[(env, method)]
    _, history = train(env, config, seed=seed)
    rows = history.dropna(subset=["eval_return"])[["step", "eval_return", "wall_time"]]
    rows = rows.assign(k=range(len(rows)))  # the index of the evaluation (its episodes' seed)
    return rows.assign(env=env, method=method, seed=seed).reset_index(drop=True)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--steps", type=int, default=20_000)
    p.add_argument("--seed-list", type=int, nargs="+", help="run these seeds instead of 0..seeds-1")
    p.add_argument("--out", type=pathlib.Path, default=OUT)
    p.add_argument("--methods", nargs="+", metavar="ENV:METHOD",
                   help="run only these and replace their rows of --out, keeping the others")
    args = p.parse_args()
    runs = [key for key in configs(args.steps) if key[1] not in CHAPTER_10_ONLY]
    if args.methods:
        runs = [tuple(m.rsplit(":", 1)) for m in args.methods]
        unknown = set(runs) - set(configs(args.steps))
        if unknown:
            p.error(f"unknown ENV:METHOD {sorted(unknown)}; known: {[f'{e}:{m}' for e, m in configs(args.steps)]}")
    frames = []
    for seed in args.seed_list or range(args.seeds):
        for env, method in runs:
            rows = run_one(env, method, seed, args.steps)
            frames.append(rows)
            print(f"{env:22s} {method:7s} seed {seed}: final evaluation {rows.eval_return.iloc[-1]:8.1f}, "
                  f"{rows.wall_time.iloc[-1]:.0f} s", flush=True)
    columns = ["env", "method", "seed", "k", "step", "eval_return", "wall_time"]
    table = pd.concat(frames)[columns]
    kept_old_rows = False
    if args.methods and args.out.exists():  # keep the rows of every other (env, method)
        old = pd.read_csv(args.out)
        replaced = pd.Series(list(zip(old.env, old.method))).isin(runs).to_numpy()
        table = pd.concat([old[~replaced], table])
        kept_old_rows = not replaced.all()
    table.to_csv(args.out, index=False, float_format="%.6g")
    if not refresh_numerics(args.out, kept_old_rows):
        print("rows written elsewhere were kept: no numerics fingerprint for", args.out.name)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
