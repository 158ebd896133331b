"""Does a learning test's threshold separate a correct solution from broken ones, on many seeds?

Runs the given training loop of an assignment with the instructor's functions and with each
broken variant (mutants of ``benchmarks/mutation.py``, named by their description), on seeds
0..N-1, and prints each variant's returns, the lowest correct and the highest broken return, and
the margin of the notebook's threshold on either side.

    python benchmarks/learning_thresholds.py 09-pathwise --seeds 20 --jobs 2 \
        --broken "no zero_grad" "Polyak xi swapped"
"""

import argparse
import contextlib
import importlib.util
import io
import multiprocessing
import os
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("mutation", ROOT / "benchmarks" / "mutation.py")
mutation = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(mutation)

# assignment: (the cell that defines the loop, the call that returns the score for a seed, the threshold)
LOOPS = {
    "09-pathwise": ("train_loop", "train_ddpg(critic_targets, actor_update, polyak_update, seed={seed})", -1100.0),
    "08-trust-regions": ("train_loop", "train_ppo(ppo_update, seed={seed}, total_steps=20_000)[0]", 350.0),
}


def _score(args):
    name, what, seed = args
    import torch

    torch.set_num_threads(1)
    path = mutation.notebook_path(ROOT / "solutions", name)
    cells = mutation.code_cells(path)
    if what != "correct":
        (mutant,) = [m for m in mutation.MUTANTS[name] if m[3] == what]
        cells = mutation.mutate(cells, mutant)
    loop_cell, call, _ = LOOPS[name]
    os.chdir(path.parent)
    namespace = {"__name__": "__main__"}
    for gid, source, is_test in cells:  # the imports, the student's functions and the given loop
        if not is_test:
            with contextlib.redirect_stdout(io.StringIO()):
                exec(compile(source, f"<cell {gid}>", "exec"), namespace)
        if gid == loop_cell:
            break
    start = time.process_time()
    value = float(eval(call.format(seed=seed), namespace))
    return name, what, seed, value, time.process_time() - start


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("name", choices=sorted(LOOPS))
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--broken", nargs="*", default=[], help="descriptions of mutants in benchmarks/mutation.py")
    args = parser.parse_args(argv)
    variants = ["correct", *args.broken]
    tasks = [(args.name, what, seed) for what in variants for seed in range(args.seeds)]
    results = {what: [] for what in variants}
    with multiprocessing.get_context("fork").Pool(args.jobs) as pool:
        for name, what, seed, value, cpu in pool.imap_unordered(_score, tasks):
            results[what].append((seed, value))
            print(f"{what:30s} seed {seed:2d}: {value:9.1f}  ({cpu:.1f} s CPU)", flush=True)
    threshold = LOOPS[args.name][2]
    print()
    for what, rows in results.items():
        values = sorted(v for _, v in rows)
        print(f"{what:30s} min {values[0]:9.1f}  median {values[len(values) // 2]:9.1f}  max {values[-1]:9.1f}")
    lowest_correct = min(v for _, v in results["correct"])
    print(f"threshold {threshold}: lowest correct {lowest_correct:.1f} (margin {lowest_correct - threshold:+.1f})")
    for what in args.broken:
        highest = max(v for _, v in results[what])
        print(f"  {what}: highest {highest:.1f} (margin {threshold - highest:+.1f})")


if __name__ == "__main__":
    main()
