"""``pgcourse grade --scheduler ADDRESS``: each submission graded as a task on a Dask cluster.

::

    instructor's machine (the client)                 each Dask worker
    ---------------------------------                 ----------------
    stage every submission into a job folder
    (grade.py, as for local grading)
    connect to the scheduler (tcp://... or a
    scheduler file); bound the retries of a task
    whose worker dies (allowed_failures = 1)
    submit one task per submission:      ------>      first task of this run on this worker:
      the job folder (a tar, in memory),                unpack the run's release (instructor and
      the run's release (a tar)                         student notebooks, template gradebook);
                                                        probe the fence here (sandbox.can_fence);
                                                        measure the reference HERE: the instructor
                                                        notebook, as many copies at once as this
                                                        worker grades at once (timing.py)
                                                      every task: unpack the job folder, give it
                                                      this worker's fence, hidden paths and
                                                      limits, grade it (worker.grade_one), return
                                       <------        the SubmissionResult (plain data) and which
                                                      worker graded it with which limits
    record each result in the class gradebook as
    it arrives (only the client writes it)
    what ran over a limit: again, alone on the
    cluster, with RERUN_FACTOR x that worker's limits

What makes a grade fair and safe holds on every worker: the kernel runs in the same sandbox
(namespaces where the worker runs as root; where it cannot, grades.csv and the summary say the
fence was off on that worker), with the same memory, process and output limits, and its time
limits come from the instructor notebook measured on that worker, under that worker's load.
grades.csv's ``worker`` and ``time_limits`` columns say where each submission was graded and
with which limits.

Faults: a worker that dies while grading (killed, out of memory, machine gone) loses nothing:
the scheduler gives its tasks to another worker. A submission whose grading kills a second
worker is not tried again (the scheduler's ``allowed_failures``, set to 1 for this run): it is
``failed`` with that reason. The client keeps no more tasks in flight than the workers have
threads, so a death counts only against the submissions that were being graded on that worker
(with one thread per worker, exactly the one that killed it; with several, all that ran there). The gradebook never leaves the client; a run that is stopped and
started again grades only what is missing, since every result is recorded as it arrives.
"""

from __future__ import annotations

import io
import shutil
import socket
import tarfile
import tempfile
import threading
import uuid
from dataclasses import dataclass, field
from pathlib import Path

ALLOWED_FAILURES = 1  # a task is retried after one dead worker, not after a second
KEY_PREFIX = "pgcourse-grade"


def connect(address):
    """A dask.distributed Client for ``tcp://host:port`` (any ``scheme://``) or a scheduler file.

    ``address`` may also be a Client already (Dask Gateway's ``cluster.get_client()``, which
    carries the gateway's credentials); it is used as it is.
    """
    from distributed import Client

    if isinstance(address, Client):
        return address
    if "://" in address:
        return Client(address, set_as_default=False)
    if not Path(address).is_file():
        raise FileNotFoundError(f"{address}: neither a scheduler address (tcp://host:port) nor a scheduler file")
    return Client(scheduler_file=address, set_as_default=False)


def bound_retries(client, allowed: int = ALLOWED_FAILURES) -> int:
    """Set the scheduler's allowed_failures (a task whose worker died is given to another worker
    at most this many times); return the bound in force."""

    def _set(dask_scheduler, allowed):
        dask_scheduler.allowed_failures = allowed
        return dask_scheduler.allowed_failures

    try:
        return int(client.run_on_scheduler(_set, allowed=allowed))
    except Exception:  # a scheduler that runs no client code: its own setting holds
        import dask

        return int(dask.config.get("distributed.scheduler.allowed-failures"))


def pack(folder: Path) -> bytes:
    """A folder as an in-memory tar (workers need not share a file system with the client)."""
    buffer = io.BytesIO()
    with tarfile.open(fileobj=buffer, mode="w:gz") as tar:
        tar.add(folder, arcname=".")
    return buffer.getvalue()


def unpack(data: bytes, folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    with tarfile.open(fileobj=io.BytesIO(data), mode="r:gz") as tar:
        tar.extractall(folder, filter="data")
    return folder


@dataclass
class Run:
    """What every task of one grading run shares (sent to each worker once)."""

    run_id: str
    release: bytes  # tar of: released.ipynb, source.ipynb, template.db
    job: dict  # the students' worker.Job, without student and limits
    limits: dict  # grade.Limits


@dataclass
class Graded:
    """A task's answer: the SubmissionResult and where and how it was graded."""

    result: object  # worker.SubmissionResult
    worker: str  # the Dask worker's address (and host name)
    fence: bool
    time_limits: str  # the limits it used, in words (grades.csv's time_limits column)
    submission_timeout: float = 0.0
    problems: list = field(default_factory=list)  # the instructor notebook fell short on this worker


@dataclass
class WorkerRun:
    """One worker's part of one run: its work area, fence and measured limits."""

    root: Path
    space: object  # worker.Workspace
    job: object  # worker.Job with this worker's fence, hidden paths and limits
    reference: object  # timing.Reference measured on this worker
    fence: bool
    name: str
    lock: threading.Lock = field(default_factory=threading.Lock)


_RUNS: dict[str, WorkerRun] = {}  # per worker process: run id -> its part (measured once)
_RUNS_LOCK = threading.Lock()


def worker_name() -> str:
    from distributed import get_worker

    return f"{get_worker().address} ({socket.gethostname()})"


def worker_threads() -> int:
    from distributed import get_worker

    return max(1, int(get_worker().state.nthreads))


def describe_limits(reference, job) -> str:
    raised = {k: v for k, v in reference.limits.items() if v > job.cell_timeout}
    text = f"measured on {reference.copies} copies ({reference.seconds:.1f} s): {job.cell_timeout:g} s per cell"
    if raised:
        text += ", " + ", ".join(f"{k} {v:g} s" for k, v in sorted(raised.items()))
    return text + f"; {reference.submission_timeout:g} s per submission"


def worker_run(run: Run) -> WorkerRun:
    """This worker's part of ``run``: made, and the reference measured, by the first task only."""
    from .grade import Limits
    from .sandbox import can_fence, hidden_paths
    from .timing import measure_reference
    from .worker import Job, Workspace

    with _RUNS_LOCK:
        if run.run_id in _RUNS:
            return _RUNS[run.run_id]
        root = Path(tempfile.mkdtemp(prefix="pgcourse-worker-"))
        root.chmod(0o700)
        unpack(run.release, root / "release")
        space = Workspace(root, root / "release" / "released.ipynb", root / "release" / "source.ipynb",
                          root / "release" / "template.db")
        fence = can_fence()
        job = Job(**{**run.job, "student": "", "fence": fence, "hide": hidden_paths([root])})
        limits = Limits(**run.limits)
        logs = root / "logs"
        logs.mkdir()
        reference = measure_reference(space, job, worker_threads(), limits, logs)
        job.cell_limits = reference.limits
        _RUNS[run.run_id] = WorkerRun(root, space, job, reference, fence, worker_name())
        return _RUNS[run.run_id]


def grade_task(run: Run, student: str, job_folder: bytes, factor: float = 1.0) -> Graded:
    """Grade one staged submission on this worker (the Dask task)."""
    from .worker import Job, grade_one

    here = worker_run(run)
    job_dir = here.root / "jobs" / f"{student}-{uuid.uuid4().hex[:8]}"
    unpack(job_folder, job_dir)
    try:
        job = Job.load(job_dir / "job.json")
        job.fence, job.hide = here.fence, here.job.hide
        job.cell_timeout = here.job.cell_timeout * factor
        job.cell_limits = {k: v * factor for k, v in here.reference.limits.items()}
        job.save(job_dir / "job.json")
        timeout = here.reference.submission_timeout * factor
        result = grade_one(job_dir, timeout)
        words = describe_limits(here.reference, here.job)
        if factor != 1:
            words = f"{factor:g}x ({words})"
        if not here.fence:
            words += "; fence off on this worker (not root, or no namespaces)"
        return Graded(result, here.name, here.fence, words, timeout, list(here.reference.problems))
    finally:
        shutil.rmtree(job_dir, ignore_errors=True)


def forget_run(run_id: str) -> None:
    """Remove this worker's work area of ``run_id`` (run on every worker at the end)."""
    with _RUNS_LOCK:
        here = _RUNS.pop(run_id, None)
    if here is not None:
        shutil.rmtree(here.root, ignore_errors=True)


def release_tar(space) -> bytes:
    """The run's release (student notebook, instructor notebook, template gradebook) as a tar."""
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        shutil.copy(space.released_nb, folder / "released.ipynb")
        shutil.copy(space.source_nb, folder / "source.ipynb")
        shutil.copy(space.template_db, folder / "template.db")
        return pack(folder)


def task_key(run_id: str, student: str, attempt: str) -> str:
    return f"{KEY_PREFIX}-{attempt}-{student}-{run_id[:8]}"


def student_of(key: str) -> str | None:
    """The student a task key names (tests use it to find the worker grading a student)."""
    if not str(key).startswith(KEY_PREFIX):
        return None
    return str(key)[len(KEY_PREFIX) + 1:].split("-", 1)[1].rsplit("-", 1)[0]


def killed_reason(error: BaseException, tries: int) -> str:
    return (f"grading it killed the worker {tries} times (the worker process died each time: out of memory, "
            f"killed, or the machine was lost); not tried again ({type(error).__name__})")


def run_all(todo, book, address, job, limits, space):
    """Grade ``todo`` [(sub, job folder)] on the cluster at ``address``; record each outcome.

    Returns ([grade.Outcome], {worker: {time_limits, fence, problems}}) for the summary.
    """
    from distributed import as_completed
    from distributed.scheduler import KilledWorker

    from .grade import judge
    from .timing import RERUN_FACTOR

    client = connect(address)
    own_client = client is not address
    run = Run(uuid.uuid4().hex, release_tar(space),
              {k: v for k, v in job.__dict__.items() if k not in ("student", "cell_limits")}, dict(limits.__dict__))
    subs = {sub.student: sub for sub, _ in todo}
    folders = {sub.student: pack(job_dir) for sub, job_dir in todo}
    workers, outcomes = {}, []
    try:
        tries = bound_retries(client) + 1
        # the run travels with each task (not scattered: scattered data dies with the workers
        # that hold it); only as many tasks as threads are in flight, so this stays small
        def submit(student, attempt, factor):
            return client.submit(grade_task, run, student, folders[student], factor,
                                 key=task_key(run.run_id, student, attempt), pure=False, retries=0)

        def record(student, graded, kind=None, text=None, failure=None):
            sub = subs[student]
            if failure is not None:
                from .grade import Outcome

                outcome = Outcome(student, "failed", [failure, *sub.flags, *sub.notes])
                book.record(student, "failed", outcome.reasons, sub.digest, None, time_limits="", worker="")
            else:
                outcome = judge(sub, graded.result, kind, text)
                workers[graded.worker] = {"time_limits": graded.time_limits, "fence": graded.fence,
                                          "problems": graded.problems}
                book.record(student, outcome.status, outcome.reasons, sub.digest, graded.result,
                            time_limits=graded.time_limits, worker=graded.worker)
            outcomes.append(outcome)

        # no more tasks in flight than the cluster has threads: each worker holds only what it
        # is grading, so a worker's death counts against those submissions alone (the
        # scheduler would otherwise hand a worker many tasks at once, and blame them all)
        waiting = sorted(folders)
        running = as_completed(loop=client.loop)

        def fill():
            while waiting and running.count() < max(1, sum(client.nthreads().values())):
                running.add(submit(waiting.pop(0), "first", 1.0))

        fill()
        over = {}
        for future in running:
            fill()
            student = student_of(future.key)
            try:
                graded = future.result()
            except KilledWorker as e:
                record(student, None, failure=killed_reason(e, tries))
                continue
            except Exception as e:  # a grader error on the worker: this student only
                record(student, None, failure=f"grader error on a worker: {type(e).__name__}: {e}")
                continue
            if graded.result.timeouts:
                over[student] = graded  # graded again alone, below; recorded then
            else:
                record(student, graded)
        for student in sorted(over):  # one at a time: alone on the cluster
            before = "; ".join(over[student].result.timeouts)
            try:
                graded = submit(student, "alone", float(RERUN_FACTOR)).result()
            except KilledWorker as e:
                record(student, None, failure=killed_reason(e, tries))
                continue
            if graded.result.timeouts:
                record(student, graded, "flag", f"time limit: {'; '.join(graded.result.timeouts)}, when graded "
                                                f"again alone with {RERUN_FACTOR}x the limits (in the parallel "
                                                f"pass: {before})")
            else:
                record(student, graded, "note", f"ran over a time limit in the parallel pass ({before}); graded "
                                                f"again alone with {RERUN_FACTOR}x the limits: no limit reached")
    finally:
        try:
            client.run(forget_run, run.run_id)
        except Exception:
            pass
        if own_client:
            client.close()
    return outcomes, workers
