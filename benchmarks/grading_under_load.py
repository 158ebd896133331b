"""Grading the instructor notebooks with every core busy: do they keep full marks, and how close
do their cells come to their time limits?

    python benchmarks/grading_under_load.py [--hogs 2] [--jobs 2] [NAME ...]

For each assignment (default: those with a training test, 01-06, 08, 09) the instructor
notebook is handed in by two students and graded with ``pgcourse grade --jobs 2`` while
``--hogs`` busy processes (``python -c 'while True: pass'``) run beside it (``--hogs 0``: no
hog). It prints, per test cell, the instructor's time in the reference run, the limit that came
out, the slowest student's time and its ratio to the limit, and the points; and the total time.
The hogs are killed at the end (by their pids). Times depend on everything else the machine
runs: report the load with the figures.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SOLUTIONS = ROOT / "solutions"
TRAINING = ["01-dps", "02-score-function", "03-reinforce", "04-baselines", "05-actor-critic", "06-gae",
            "08-trust-regions", "09-pathwise"]


def grade_instructor(name: str, jobs: int) -> tuple[list[dict], dict, dict, float]:
    from pgcourse.grading.classbook import ClassBook
    from pgcourse.grading.grade import grade

    (notebook,) = sorted((SOLUTIONS / name).glob("*.ipynb"))
    with tempfile.TemporaryDirectory() as tmp:
        for student in ("ann", "bob"):
            folder = Path(tmp) / "submissions" / student / name
            folder.mkdir(parents=True)
            shutil.copy(notebook, folder / notebook.name)
        start = time.perf_counter()
        rows = grade(Path(tmp) / "submissions", name, Path(tmp) / "out", solutions=SOLUTIONS, jobs=jobs,
                     echo=lambda s: None)
        seconds = time.perf_counter() - start
        book = ClassBook(Path(tmp) / "out" / "instructor", name)
        return rows, book.reference, {s: i.get("cells", {}) for s, i in book.students.items()}, seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("names", nargs="*", default=TRAINING)
    parser.add_argument("--hogs", type=int, default=2)
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    os.environ["PGCOURSE_QUIET"] = "1"
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}; {args.hogs} busy processes, "
          f"--jobs {args.jobs}")
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(args.hogs)]
    try:
        for name in args.names:
            rows, reference, cells, seconds = grade_instructor(name, args.jobs)
            print(f"\n{name}: graded in {seconds:.1f} s; reference {reference['seconds']:.1f} s; "
                  f"statuses {[r['status'] for r in rows]}; problems {reference['problems'] or 'none'}")
            print(f"  {'cell':<32} {'instructor':>10} {'limit':>7} {'slowest':>8} {'ratio':>6}  points")
            tests = [k for k, f in cells[rows[0]["student"]].items() if f.get("test")]
            for key in tests:
                slowest = max(cells[s][key]["seconds"] or 0 for s in cells)
                limit = reference["limits"].get(key, 0)
                points = " ".join(r[key] for r in rows if key in r)
                print(f"  {key:<32} {reference['times'].get(key, 0):>9.1f}s {limit:>6.0f}s {slowest:>7.1f}s "
                      f"{slowest / limit if limit else 0:>6.2f}  {points}")
            manual = [c for c in rows[0]["manual_pending"].split()]
            autograded = [float(r["total"]) for r in rows]
            print(f"  totals {autograded} of {rows[0]['max']} (written answers pending: {' '.join(manual)}); "
                  f"full marks on every test cell: {all(cells[s][k].get('error') == '' for s in cells for k in tests)}")
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait()
    print(f"\nload average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
