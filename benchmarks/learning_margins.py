"""How far the learning tests of assignments 08 and 09 are from their thresholds, on many seeds.

A learning test runs a student's functions together in the notebook's given training loop, with
seed 0, and asks for a return threshold.  It should pass for every correct solution, whatever the
seed, with a margin; this script measures that margin over ``--seeds`` seeds.  It also runs the
loop with some of the usual mistakes (``benchmarks/mutation.py``'s mutants, by description) to
show whether a threshold could tell them apart from a correct solution.  Where it cannot, the
mistake must be caught by a test on fixed inputs instead; the mutation sweep shows which test
does (in the grader, a function that failed its own test is replaced by the reference in the
training run, so the learning test never sees these mistakes).

    python benchmarks/learning_margins.py 09-pathwise --seeds 20 --mistakes "no zero_grad,Polyak xi swapped"
    python benchmarks/learning_margins.py 08-trust-regions --seeds 20

Each run uses one torch thread; ``--processes`` runs that many at once.  Prints, per variant,
the result of every seed, the worst one and its distance to the threshold, and the CPU seconds.
"""

import argparse
import multiprocessing
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import mutation  # noqa: E402 - a sibling script: the notebooks' cells and the mutants

# The training run of each learning test, as the test cell calls it but with any seed: the figure
# it is judged by, the threshold, and whether a higher figure is better.
RUNS = {
    # the run stops at the first evaluation of 350 or more; a run that never gets there counts as inf
    "08-trust-regions": ("(lambda best, steps: steps if best >= 350 else float('inf'))"
                         "(*train_ppo(ppo_update, seed=SEED, total_steps=30_000))", 30_000,
                         "environment steps to an evaluation return of 350 (budget 30,000)", False),
    "09-pathwise": ("train_ddpg(critic_targets, actor_update, polyak_update, seed=SEED)", -1100.0,
                    "best evaluation return within 3,000 steps", True),
}


def _score(task):
    name, cells, seed = task
    import torch

    torch.set_num_threads(1)
    namespace = {"__name__": "__main__"}
    for _, source, is_test in cells:
        if not is_test:  # the solution and given cells; the tests are what is measured here
            exec(compile(source, "<cell>", "exec"), namespace)
    start = time.process_time()
    value = eval(RUNS[name][0].replace("SEED", str(seed)), namespace)
    return seed, float(value), time.process_time() - start


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("name", choices=sorted(RUNS))
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--mistakes", default="", help="comma-separated mutant descriptions from mutation.py")
    parser.add_argument("--processes", type=int, default=1)
    args = parser.parse_args(argv)
    path = mutation.notebook_path(mutation.ROOT / "solutions", args.name)
    cells = mutation.code_cells(path)
    by_description = {m[3]: m for m in mutation.MUTANTS[args.name]}
    variants = {"correct": cells}
    for description in filter(None, args.mistakes.split(",")):
        variants[description] = mutation.mutate(cells, by_description[description])
    expression, threshold, what, higher_is_better = RUNS[args.name]
    sign = 1 if higher_is_better else -1
    print(f"{args.name}: {what}; threshold {threshold:g}; seeds 0-{args.seeds - 1}")
    os.chdir(path.parent)
    with multiprocessing.get_context("fork").Pool(args.processes) as pool:
        for variant, variant_cells in variants.items():
            results = sorted(pool.map(_score, [(args.name, variant_cells, s) for s in range(args.seeds)]))
            values = [v for _, v, _ in results]
            worst, best = (min(values), max(values)) if higher_is_better else (max(values), min(values))
            passing = sum(sign * (v - threshold) >= 0 for v in values)
            print(f"  {variant}: " + " ".join(f"{v:.0f}" for v in values))
            print(f"    worst {worst:.1f} (threshold {threshold:g}, margin {sign * (worst - threshold):+.1f}), "
                  f"best {best:.1f}; {passing} of {len(values)} seeds pass; "
                  f"CPU {sum(c for _, _, c in results) / len(results):.1f} s per run (max {max(c for *_, c in results):.1f})",
                  flush=True)


if __name__ == "__main__":
    sys.exit(main())
