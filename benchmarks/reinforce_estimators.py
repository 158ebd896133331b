"""Learning curves of REINFORCE on CartPole-v1 with Algorithms 1, 2 and 3, over 10 seeds.

Writes ``benchmarks/reinforce_estimators.csv`` (one row per iteration: method, seed, step,
mean_return, wall_time), which Chapter 3 plots after checking seed 0 against a live run
(``check``). Every method runs on the same seeds.

    python benchmarks/reinforce_estimators.py [--seeds 10] [--steps 100000]
"""

import pathlib

import learning_curves

from pgcourse.algos import reinforce

METHODS = {
    "Algorithm 1: R(tau)": (reinforce, dict(estimator="return")),
    "Algorithm 2: G_t": (reinforce, dict(estimator="reward_to_go")),
    "Algorithm 3: G_t, gamma=0.99": (reinforce, dict(estimator="discounted", gamma=0.99)),
}
OUT = pathlib.Path(__file__).with_suffix(".csv")
STEPS = 100_000


def main():
    learning_curves.run(METHODS, OUT, __doc__.splitlines()[0], default_steps=STEPS)


def check(seed=0):
    """Re-run ``seed`` of every method and compare with the CSV (raises if it is out of date)."""
    return learning_curves.check(METHODS, OUT, STEPS, seed)


if __name__ == "__main__":
    main()
