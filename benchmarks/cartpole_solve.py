"""Steps and seconds a reference algorithm needs to first reach an evaluation return of 475.

Every seed trains ``pgcourse.algos.<ALGO>`` on CartPole-v1 with its default settings (only the
step budget is raised to ``--max-steps``), evaluates the deterministic policy on 20 fresh episodes
every K environment steps (``Config.eval_every_steps``), and stops at the first evaluation with a
mean return of at least 475. Printed per seed: the environment steps and the training seconds
(collection and updates; evaluations excluded) at that evaluation; then the count of seeds that
got there and the medians over them.

    python benchmarks/cartpole_solve.py vpg [--seeds 10] [--eval-every 1000] [--max-steps 150000]
    python benchmarks/cartpole_solve.py a2c [--seeds 10] [--eval-every 1000]
"""

import argparse
import os
import time

import numpy as np

from pgcourse import algos

TARGET = 475.0
EVAL_EVERY_STEPS = 1_000  # environment steps between evaluations, the same for every algorithm


def time_to_target(algo, seed, eval_every, max_steps):
    """(steps, seconds) at the first evaluation >= TARGET, or (None, seconds trained)."""
    config = algo.Config(total_steps=max_steps, eval_every_steps=eval_every, stop_return=TARGET)
    _, history = algo.train("CartPole-v1", config, seed=seed)
    hits = history[history["eval_return"] >= TARGET] if "eval_return" in history else history[:0]
    if len(hits):
        return int(hits["step"].iloc[0]), float(hits["wall_time"].iloc[0])
    return None, float(history["wall_time"].iloc[-1])


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("algo", choices=algos.ALGORITHMS)
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--eval-every", type=int, default=EVAL_EVERY_STEPS,
                        help="K, environment steps between evaluations")
    parser.add_argument("--max-steps", type=int, default=150_000)
    args = parser.parse_args()
    algo = algos.get(args.algo)
    eval_every = args.eval_every

    print(f"{args.algo} defaults: {algo.Config()}")
    print(f"load average before: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print(f"{'seed':>4} {'steps':>8} {'seconds':>8}")
    solved, start = [], time.perf_counter()
    for seed in range(args.seeds):
        steps, seconds = time_to_target(algo, seed, eval_every, args.max_steps)
        print(f"{seed:>4} {steps if steps else 'never':>8} {seconds:>8.1f}", flush=True)
        if steps is not None:
            solved.append((steps, seconds))
    print(f"reached {TARGET:g} in {len(solved)}/{args.seeds} seeds within {args.max_steps} steps")
    if solved:
        steps, seconds = np.array(solved).T
        print(f"median steps {np.median(steps):.0f}, median seconds {np.median(seconds):.1f}")
    print(f"total {time.perf_counter() - start:.0f} s; load average after: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
