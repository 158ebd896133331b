"""How long each autograded test cell of the instructor notebooks takes (the grader allows 30 s).

Runs a notebook's cells in-process, in order, and prints the wall time of every test cell,
slowest first.  Run it once on a quiet machine and once with every core busy to see the margin.

    python benchmarks/test_cell_times.py                  # every assignment
    python benchmarks/test_cell_times.py 06-gae 03-reinforce
"""

import argparse
import contextlib
import io
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from mutation import MUTANTS, ROOT, code_cells, notebook_path  # noqa: E402


def cell_times(path):
    """[(grade_id, wall seconds, CPU seconds)] of the test cells of one notebook (fails if a cell fails).

    The CPU time hardly depends on the load of the machine; the wall time is what the limit sees.
    """
    os.chdir(path.parent)
    namespace = {"__name__": "__main__"}
    times = []
    for gid, source, is_test in code_cells(path):
        start, cpu = time.perf_counter(), time.process_time()
        with contextlib.redirect_stdout(io.StringIO()):
            exec(compile(source, f"<cell {gid}>", "exec"), namespace)
        if is_test:
            times.append((gid, time.perf_counter() - start, time.process_time() - cpu))
    return times


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", help="assignments (default: all)")
    args = parser.parse_args(argv)
    import torch
    torch.set_num_threads(1)
    for name in args.names or list(MUTANTS):
        times = cell_times(notebook_path(ROOT / "solutions", name))
        slowest = sorted(times, key=lambda row: -row[1])[:3]
        print(f"{name:20s} " + "  ".join(f"{gid} {wall:5.1f} s (CPU {cpu:4.1f} s)" for gid, wall, cpu in slowest),
              flush=True)


if __name__ == "__main__":
    main()
