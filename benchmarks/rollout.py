"""Steps per second of pgcourse.rollout against the raw stepping rate of the same vector env.

    python benchmarks/rollout.py [--envs 16] [--steps 200000]

The raw rate (random actions, nothing recorded) is the limit; the ratio says how much of it a
rollout with a 64x64 MLP policy keeps. The last column is the CPU time (process time, so less
sensitive to a busy machine than the rates) of the critic's pass over one 128-step segment.
"""

import argparse
import time

import numpy as np
import torch

from pgcourse.policies import CategoricalMLP, ValueMLP
from pgcourse.rollout import Collector, _add_values, make_vec_env


def raw_rate(num_envs, total_steps, seed=0):
    envs = make_vec_env("CartPole-v1", num_envs)
    envs.reset(seed=seed)
    rng = np.random.default_rng(seed)
    n_calls = total_steps // num_envs
    actions = rng.integers(0, 2, size=(n_calls, num_envs))
    start = time.perf_counter()
    for a in actions:
        envs.step(a)
    return n_calls * num_envs / (time.perf_counter() - start)


def collector_rate(num_envs, total_steps, with_values, seed=0):
    torch.manual_seed(seed)
    policy, critic = CategoricalMLP(4, 2, (64, 64)), ValueMLP(4, (64, 64))
    collector = Collector(make_vec_env("CartPole-v1", num_envs), seed=seed)
    segment = 128
    start, before = time.perf_counter(), collector.total_steps
    while collector.total_steps - before < total_steps:
        collector.segment(policy, segment, value_fn=critic if with_values else None)
    return (collector.total_steps - before) / (time.perf_counter() - start)


def value_pass_ms(num_envs, seed=0, repeats=50):
    """CPU milliseconds of filling values and next_values of one 128-step segment."""
    torch.manual_seed(seed)
    policy, critic = CategoricalMLP(4, 2, (64, 64)), ValueMLP(4, (64, 64))
    batch = Collector(make_vec_env("CartPole-v1", num_envs), seed=seed).segment(policy, 128)
    start = time.process_time()
    for _ in range(repeats):
        _add_values(batch, critic)
    return (time.process_time() - start) / repeats * 1e3


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", type=int, nargs="+", default=[1, 16, 64])
    parser.add_argument("--steps", type=int, default=200_000)
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(f"{'envs':>5} {'raw steps/s':>12} {'rollout steps/s':>16} {'ratio':>6} "
          f"{'+values steps/s':>16} {'ratio':>6} {'value pass ms CPU':>18}")
    for n in args.envs:
        steps = args.steps if n > 1 else args.steps // 10
        raw = raw_rate(n, steps)
        plain = collector_rate(n, steps, with_values=False)
        valued = collector_rate(n, steps, with_values=True)
        print(f"{n:>5} {raw:>12,.0f} {plain:>16,.0f} {plain / raw:>6.2f} {valued:>16,.0f} {valued / raw:>6.2f} "
              f"{value_pass_ms(n):>18.2f}")


if __name__ == "__main__":
    main()
