"""Grading on a Dask cluster against the local pool, and what 5,000 submissions would cost.

    python benchmarks/grading_cluster.py [--students 60] [--workers 2] [--assignment tiny]

A class of ``--students`` copies of the fixture submissions (correct, exception and
name-error in turn, of the fixture assignment ``tiny`` in tests/fixtures/grading, or of
00-intro's samples with ``--assignment 00-intro``) is graded twice into fresh output folders:
with the local pool (``--jobs W``) and on a ``LocalCluster`` of W worker processes with one
thread each (``--scheduler``). It prints both wall times and their ratio, checks that the two
grades.csv agree, and fits the scaling model

    T(n submissions, N workers) = R + n c / N + n o

R: one reference run (each worker measures the instructor notebook once, all at once);
c: one submission's grading on one worker (the mean seconds a worker spent on it);
o: what the client does for each task, one after another (pack the job folder, submit, record
   the result in the class gradebook) plus the scheduler's own cost per task (measured with
   1,000 empty tasks on the same cluster). o does not shrink with N: it bounds the speed-up.

Times depend on everything else the machine runs: report the load with the figures.
"""

from __future__ import annotations

import argparse
import csv
import os
import shutil
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = ROOT / "tests" / "fixtures" / "grading"


def make_class(folder: Path, assignment: str, n: int) -> Path:
    if assignment == "tiny":
        source, cases = FIXTURES / "submissions", ["correct", "exception", "name-error"]
    else:
        source, cases = ROOT / "samples" / "submissions", ["correct", "partly-wrong", "empty"]
    for i in range(n):
        shutil.copytree(source / cases[i % len(cases)], folder / f"student-{i:04d}")
    return folder


def read(path: Path) -> dict:
    with open(path, newline="") as f:
        return {r["student"]: {k: v for k, v in r.items() if k not in ("worker", "time_limits")}
                for r in csv.DictReader(f)}


def scheduler_overhead(client, tasks: int = 1000) -> float:
    """Seconds per task of submitting and gathering ``tasks`` empty tasks."""
    start = time.perf_counter()
    futures = client.map(lambda i: i, range(tasks), pure=False)
    client.gather(futures)
    return (time.perf_counter() - start) / tasks


def main() -> None:
    import logging

    from distributed import Client, LocalCluster

    from pgcourse.grading import classbook, cluster
    from pgcourse.grading.grade import Limits, grade

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--students", type=int, default=60)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--assignment", default="tiny", choices=("tiny", "00-intro"))
    args = p.parse_args()
    solutions = FIXTURES / "solutions" if args.assignment == "tiny" else ROOT / "solutions"
    limits = Limits(cell_timeout=3, submission_timeout=180, memory_mb=1536) if args.assignment == "tiny" else Limits()

    # the client's share of each task: time spent recording results (the gradebook) and packing
    spent = {"record": 0.0, "pack": 0.0}

    def timed(name, function):
        def wrapper(*a, **k):
            start = time.perf_counter()
            try:
                return function(*a, **k)
            finally:
                spent[name] += time.perf_counter() - start
        return wrapper

    with tempfile.TemporaryDirectory(prefix="pgcourse-bench-") as tmp:
        tmp = Path(tmp)
        subs = make_class(tmp / "submissions", args.assignment, args.students)
        print(f"{args.students} submissions of {args.assignment}; {os.cpu_count()} cores, "
              f"load average {os.getloadavg()[0]:.1f} at the start", flush=True)

        start = time.perf_counter()
        grade(subs, args.assignment, tmp / "local", solutions=solutions, jobs=args.workers, limits=limits,
              echo=lambda text: None)
        local = time.perf_counter() - start
        print(f"local pool, --jobs {args.workers}: {local:.1f} s", flush=True)

        with LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True,
                          dashboard_address=None, silence_logs=logging.ERROR) as local_cluster:
            with Client(local_cluster, set_as_default=False) as client:
                overhead = scheduler_overhead(client)
            record, pack = classbook.ClassBook.record, cluster.pack
            classbook.ClassBook.record = timed("record", record)
            cluster.pack = timed("pack", pack)
            printed = []
            start = time.perf_counter()
            try:
                grade(subs, args.assignment, tmp / "dask", solutions=solutions, limits=limits,
                      echo=printed.append, scheduler=local_cluster.scheduler_address)
            finally:
                classbook.ClassBook.record, cluster.pack = record, pack
            on_cluster = time.perf_counter() - start
        print(f"LocalCluster, {args.workers} workers x 1 thread: {on_cluster:.1f} s "
              f"({on_cluster / local:.2f} x the local pool)", flush=True)
        same = read(tmp / "local" / "grades.csv") == read(tmp / "dask" / "grades.csv")
        print(f"the same grades.csv (but the worker columns): {same}")

        state = classbook.ClassBook(classbook.Layout(tmp / "dask").instructor, args.assignment).students
        seconds = [info["seconds"] for info in state.values() if info.get("seconds")]
        c = sum(seconds) / len(seconds)
        references = [line for line in printed[0].splitlines() if line.startswith("worker ")]
        ref = max(float(line.split("copies (")[1].split(" s)")[0]) for line in references)
        o_client = (spent["record"] + spent["pack"]) / args.students
        o = o_client + overhead
        print(f"per submission on a worker c = {c:.2f} s; reference run R = {ref:.1f} s; "
              f"client per task {o_client * 1000:.0f} ms (recording {spent['record'] / args.students * 1000:.0f} ms, "
              f"packing {spent['pack'] / args.students * 1000:.0f} ms) + scheduler per task {overhead * 1000:.1f} ms")
        model = ref + args.students * c / args.workers + args.students * o
        print(f"model for this run: {model:.1f} s (measured {on_cluster:.1f} s)")
        n = 5000
        for workers in (2, 10, 50, 200, 1000):
            total = ref + n * c / workers + n * o
            print(f"  5,000 submissions on {workers:>4} workers: {total / 3600:6.2f} h "
                  f"(of which the client's serial share {n * o / 60:.1f} min)")


if __name__ == "__main__":
    main()
