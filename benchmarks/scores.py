"""Time of the per-sample scores of a network policy: pgcourse.score.per_sample_scores (through
baselines.step_scores) against one backward pass per step.

    python benchmarks/scores.py [--steps 2048] [--hidden 32 32]

Both give the same (T, d) matrix of grad_theta log pi_theta(a_t | s_t) (checked). Figures are
the best of a few repeats, wall-clock and CPU (process) time; CPU time is steadier on a busy
machine.
"""

import argparse
import time

import torch

from pgcourse.baselines import step_scores
from pgcourse.policies import CategoricalMLP


def one_backward_per_step(policy, obs, actions):
    params = list(policy.parameters())
    rows = []
    for s, a in zip(obs, actions):
        grads = torch.autograd.grad(policy(s.unsqueeze(0)).log_prob(a.unsqueeze(0)).sum(), params)
        rows.append(torch.cat([g.reshape(-1) for g in grads]))
    return torch.stack(rows)


def best_time(fn, repeats):
    fn()  # warm-up: the first vmap loads torch's compiler stack
    wall, cpu = float("inf"), float("inf")
    for _ in range(repeats):
        w, c = time.perf_counter(), time.process_time()
        fn()
        wall, cpu = min(wall, time.perf_counter() - w), min(cpu, time.process_time() - c)
    return wall, cpu


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2048)
    parser.add_argument("--hidden", type=int, nargs="+", default=[32, 32])
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    policy = CategoricalMLP(4, 2, tuple(args.hidden))
    obs = torch.randn(args.steps, 4)
    with torch.no_grad():
        actions = policy(obs).sample()
    torch.testing.assert_close(step_scores(policy, obs, actions), one_backward_per_step(policy, obs, actions))
    d = sum(p.numel() for p in policy.parameters())
    print(f"{args.steps} steps, hidden {tuple(args.hidden)}, d = {d}")
    for name, fn, repeats in [("per_sample_scores (vmap of grad)", lambda: step_scores(policy, obs, actions), 7),
                              ("one backward pass per step", lambda: one_backward_per_step(policy, obs, actions), 2)]:
        wall, cpu = best_time(fn, repeats)
        print(f"  {name:34s} wall {wall * 1e3:8.1f} ms   cpu {cpu * 1e3:8.1f} ms")


if __name__ == "__main__":
    main()
