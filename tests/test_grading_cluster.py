"""``pgcourse grade --scheduler``: grading on a real Dask LocalCluster of two worker processes.

The grades must be those of local grading; a worker killed (SIGKILL) while it grades loses
nothing; a submission during whose grading the worker dies every time ends ``failed`` after two
dead workers. (The tests run as root, so the kernels are fenced and student code cannot reach
the Dask worker: the deaths are dealt by the test, to the worker process grading that student.)
"""

import csv
import os
import shutil
import signal
import threading
import time
from pathlib import Path

import pytest

from pgcourse.grading import cluster
from pgcourse.grading.grade import Limits, grade

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = ROOT / "tests" / "fixtures" / "grading"
LIMITS = Limits(cell_timeout=3, submission_timeout=180, memory_mb=1536, max_output_chars=20_000)
# a few fixture cases with different outcomes: full marks, an exception, partial, a dead
# kernel, not a notebook, an edited test cell (restored)
CASES = ["correct", "exception", "name-error", "kill-kernel", "not-json", "edited-test"]
WHERE = ("worker", "time_limits")  # the columns that say where a submission was graded

pytestmark = pytest.mark.xdist_group("grading")


@pytest.fixture(scope="module")
def dask_cluster():
    import logging

    import dask
    from distributed import LocalCluster

    # a killed worker's nanny starts a new one; LocalCluster drops the nanny if the new worker
    # has not registered within lost-worker-timeout (15 s), which a busy machine can exceed
    with dask.config.set({"distributed.deploy.lost-worker-timeout": "10 minutes"}):
        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                          silence_logs=logging.ERROR) as local:
            yield local


def fixture_class(base: Path, students=CASES) -> Path:
    folder = base / "submissions"
    for student in students:
        shutil.copytree(FIXTURES / "submissions" / student, folder / student)
    return folder


def read(path: Path) -> dict:
    with open(path, newline="") as f:
        return {row["student"]: row for row in csv.DictReader(f)}


def without_where(rows: dict) -> dict:
    return {s: {k: v for k, v in r.items() if k not in WHERE} for s, r in rows.items()}


def grade_tiny(submissions: Path, out: Path, **kwargs):
    printed = []
    grade(submissions, "tiny", out, solutions=FIXTURES / "solutions", jobs=2, limits=LIMITS,
          echo=printed.append, **kwargs)
    return read(out / "grades.csv"), printed[0]


@pytest.fixture(scope="module")
def tiny_local(tmp_path_factory):
    base = tmp_path_factory.mktemp("tiny-local")
    return grade_tiny(fixture_class(base), base / "out")[0]


def test_fixtures_graded_on_the_cluster_as_locally(tmp_path, dask_cluster, tiny_local):
    rows, summary = grade_tiny(fixture_class(tmp_path), tmp_path / "out", scheduler=dask_cluster.scheduler_address)
    assert without_where(rows) == without_where(tiny_local)
    assert {r["status"] for r in rows.values()} == {"graded", "flagged", "failed"}  # the cases differ
    workers = set(dask_cluster.scheduler_info["workers"])
    for student, row in rows.items():
        if student == "not-json":  # not a notebook: never sent to a worker
            assert row["worker"] == ""
            continue
        assert row["worker"].split(" ")[0] in workers, row
        assert "per cell" in row["time_limits"] and "per submission" in row["time_limits"]
    assert all(r["worker"] == "" for r in tiny_local.values())
    assert summary.count("\nworker tcp://") == len({r["worker"] for r in rows.values() if r["worker"]})
    # started again on the same folder: nothing is missing, nothing is graded
    _, again = grade_tiny(tmp_path / "submissions", tmp_path / "out", scheduler=dask_cluster.scheduler_address)
    assert again.startswith(f"0 of {len(CASES)} submissions graded in this run")


def test_samples_graded_on_the_cluster_as_locally(tmp_path, dask_cluster):
    samples = ROOT / "samples" / "submissions"
    grade(samples, "00-intro", tmp_path / "local", solutions=ROOT / "solutions", jobs=2, echo=lambda text: None)
    grade(samples, "00-intro", tmp_path / "dask", solutions=ROOT / "solutions", echo=lambda text: None,
          scheduler=dask_cluster.scheduler_address)
    local, dask = read(tmp_path / "local" / "grades.csv"), read(tmp_path / "dask" / "grades.csv")
    assert without_where(local) == without_where(dask) and len(dask) == 3
    assert float(dask["correct"]["total"]) > float(dask["partly-wrong"]["total"]) > float(dask["empty"]["total"])


class Killer(threading.Thread):
    """SIGKILLs the Dask worker process that is grading ``student``, up to ``times`` times."""

    def __init__(self, address: str, student: str, times: int, delay: float = 2.0):
        super().__init__(daemon=True)
        self.address, self.student, self.times, self.delay = address, student, times, delay
        self.kills, self.killed, self.stop = 0, [], threading.Event()

    def grading(self, client):
        for worker, keys in client.processing().items():
            if any(cluster.student_of(str(k)) == self.student for k in keys):
                return worker
        return None

    def run(self):
        from distributed import Client

        with Client(self.address, set_as_default=False) as client:
            while self.kills < self.times and not self.stop.is_set():
                worker = self.grading(client)
                if worker is None:
                    time.sleep(0.2)
                    continue
                time.sleep(self.delay)  # let it start grading
                if self.grading(client) != worker:
                    continue
                pid = client.run(os.getpid, workers=[worker])[worker]
                os.kill(pid, signal.SIGKILL)
                self.kills += 1
                self.killed.append(worker)
                while worker in client.scheduler_info(n_workers=-1)["workers"]:  # until the scheduler knows
                    time.sleep(0.2)


def test_a_worker_killed_while_grading_loses_nothing(tmp_path, dask_cluster):
    killer = Killer(dask_cluster.scheduler_address, "exception", times=1)
    killer.start()
    try:
        rows, _ = grade_tiny(fixture_class(tmp_path, ["correct", "exception"]), tmp_path / "out",
                             scheduler=dask_cluster.scheduler_address)
    finally:
        killer.stop.set()
        killer.join()
    assert killer.kills == 1
    # graded by another worker (or the killed one's replacement), with the points it earns
    assert rows["exception"]["worker"] and not rows["exception"]["worker"].startswith(killer.killed[0] + " ")
    assert rows["exception"]["status"] == "graded" and rows["exception"]["test_add"] == "0"
    assert rows["exception"]["test_discounted"] == "2"
    assert rows["correct"]["status"] == "graded" and rows["correct"]["test_add"] == "1"


def test_a_submission_that_kills_every_worker_fails_after_two(tmp_path, dask_cluster):
    submissions = fixture_class(tmp_path, ["correct"])
    shutil.copytree(FIXTURES / "submissions" / "correct", submissions / "poison")
    killer = Killer(dask_cluster.scheduler_address, "poison", times=5)
    killer.start()
    try:
        rows, summary = grade_tiny(submissions, tmp_path / "out", scheduler=dask_cluster.scheduler_address)
    finally:
        killer.stop.set()
        killer.join()
    assert killer.kills == 2  # one retry after the first dead worker, none after the second
    assert rows["poison"]["status"] == "failed" and "killed the worker 2 times" in rows["poison"]["reason"]
    assert rows["correct"]["status"] == "graded" and float(rows["correct"]["total"]) == float(rows["correct"]["max"]) - 2  # the written answer waits for hand grading
    assert "failed   poison: grading it killed the worker 2 times" in summary
