"""Autograde submissions, one after another: ``python -m pgcourse.grading.worker``, and its client.

The grader prepares a private folder for each submission (:meth:`Workspace.prepare`)::

    <job>/course/submitted/<student>/<assignment>/<notebook>.ipynb   the staged submission
    <job>/course/source/<assignment>/                                 data files, no notebooks
    <job>/db/gradebook.db                                             a copy of the release's gradebook
    <job>/job.json                                                    what to do (see Job)

and writes the job folder's path to the worker's standard input. nbgrader's ``autograde``
restores the locked cells (and the hidden tests) from the gradebook, executes the notebook in
a fresh sandboxed kernel (sandbox.py), and records the scores in this copy of the gradebook.
The worker writes them to ``<job>/result.json`` and answers with a line ``done``; the grader
merges them into the class gradebook, so only one process ever writes that one.

A worker is trusted code (student code runs only in the kernels it starts), so it serves one
submission after another and pays for importing nbgrader once. A submission that hangs is
stopped by the grader at its wall-clock limit: it kills the worker's process group, the
kernel dies with it (PR_SET_PDEATHSIG), and a new worker takes the next submission.

The client half (used by grade.py, and by anything else that schedules gradings):

* :class:`WorkerProcess` starts a worker and hands it one job folder at a time;
* :func:`grade_one` grades one prepared job folder and returns a :class:`SubmissionResult`,
  plain data made on the machine that ran the submission (the graded notebook, its feedback
  page, its scores and what the notebook shows), so a scheduler may run it anywhere;
* :func:`grade_many` grades several, N at a time, each worker process serving many.
"""

from __future__ import annotations

import json
import logging
import os
import select
import signal
import subprocess
import sys
import time
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path

from . import tamper
from .collect import Submission, stage
from .course import course_config, fast_gradebooks, feedback_converter, skip_iri_grammar

KERNEL_NAME = "pgcourse-grading"


@dataclass
class Job:
    student: str
    assignment: str
    notebook: str
    cell_timeout: float = 30  # the limit of a cell that cell_limits does not name
    cell_limits: dict = field(default_factory=dict)  # cell name (timing.cell_key) -> seconds
    memory_mb: int = 4096
    max_output_chars: int = 20_000
    fence: bool = True
    hide: list = field(default_factory=list)
    uid: int = 65534
    gid: int = 65534

    @classmethod
    def load(cls, path: Path) -> "Job":
        return cls(**json.loads(Path(path).read_text()))

    def save(self, path: Path) -> None:
        Path(path).write_text(json.dumps(asdict(self), indent=1))


def write_kernelspec(job_dir: Path, job: Job) -> Path:
    """A kernelspec whose command is sandbox.py; returns the folder to put on JUPYTER_PATH."""
    settings = {
        "fence": job.fence,
        "hide": job.hide,
        # what the kernel must still see: the interpreter, its environment, this package
        "reveal": sorted({str(Path(p).resolve()) for p in (sys.base_prefix, sys.prefix, Path(__file__).parents[1])}),
        "uid": job.uid,
        "gid": job.gid,
        "memory_mb": job.memory_mb,
        "max_processes": 2048,  # per user (nobody), threads included, all kernels together
        "max_file_mb": 64,
        # short tracebacks: the error line only, never the (hidden) source of the test cell
        "kernel_args": ["--InteractiveShell.xmode=Minimal",
                        "--IPKernelApp.extensions=pgcourse.grading.guard"],
    }
    (job_dir / "sandbox.json").write_text(json.dumps(settings, indent=1))
    spec_dir = job_dir / "jupyter" / "kernels" / KERNEL_NAME
    spec_dir.mkdir(parents=True, exist_ok=True)
    spec = {
        "argv": [sys.executable, "-I", str(Path(__file__).with_name("sandbox.py")),
                 str(job_dir / "sandbox.json"), "{connection_file}"],
        "display_name": "Python 3 (grading sandbox)",
        "language": "python",
        "interrupt_mode": "signal",
    }
    (spec_dir / "kernel.json").write_text(json.dumps(spec, indent=1))
    return job_dir / "jupyter"


def read_grades(db: Path, job: Job) -> dict:
    """The submission's grades and automatic comments, as nbgrader stored them."""
    from nbgrader.api import Gradebook

    with Gradebook(f"sqlite:///{db}") as gb:
        notebook = gb.find_submission_notebook(job.notebook, job.assignment, job.student)
        return {
            "grades": {g.name: {"auto_score": g.auto_score, "needs_manual_grade": bool(g.needs_manual_grade),
                                "max_score": float(g.max_score)} for g in notebook.grades},
            "comments": {c.name: c.auto_comment for c in notebook.comments},
        }


class _Collect(logging.Handler):
    """Keeps nbgrader's warnings and errors (they name restored cells and failures)."""

    def __init__(self):
        super().__init__(logging.WARNING)
        self.messages = []

    def emit(self, record):
        message = record.getMessage()
        # every hidden-test cell "changed" (upstream issue #1961); tamper.py says what did
        if not message.startswith("Attribute 'checksum' for cell"):
            self.messages.append(message)


def run(job_dir: Path) -> dict:
    """Autograde the job in ``job_dir``; return (and write to result.json) what happened."""
    from nbgrader.converters import Autograde
    from nbgrader.coursedir import CourseDirectory
    from nbgrader.preprocessors import Execute, LimitOutput

    from .output import CapOutput, Explain
    from .timing import limit_for

    warnings.filterwarnings("ignore", module="nbgrader")  # SQLAlchemy notices from nbgrader
    job_dir = Path(job_dir)
    job = Job.load(job_dir / "job.json")
    fast_gradebooks()
    os.environ["JUPYTER_PATH"] = str(write_kernelspec(job_dir, job))
    os.environ["JUPYTER_RUNTIME_DIR"] = str(job_dir / "runtime")
    db = job_dir / "db" / "gradebook.db"
    config = course_config(
        job_dir / "course", db,
        # no graceful kernel shutdown: the outputs are in, and it saves seconds per submission
        Execute={"timeout": int(job.cell_timeout), "kernel_name": KERNEL_NAME, "extra_arguments": [],
                 "shutdown_kernel": "immediate",
                 # one limit per cell (timing.py); nbgrader's Execute is nbclient's client
                 "timeout_func": lambda cell: limit_for(cell, job.cell_limits, job.cell_timeout)},
        Explain={"limits": job.cell_limits, "default_limit": float(job.cell_timeout)},
        OverwriteCells={"add_missing_cells": True},
        LimitOutput={"max_lines": 1000, "max_traceback": 100},
        CapOutput={"max_chars": job.max_output_chars},
    )
    # nbgrader's own list, with plain-words errors right after the run (before the scores are
    # read) and the character cap right after its line cap
    pipeline = list(Autograde.class_traits()["autograde_preprocessors"].default())
    pipeline.insert(pipeline.index(Execute) + 1, Explain)
    pipeline.insert(pipeline.index(LimitOutput) + 1, CapOutput)
    config.Autograde.autograde_preprocessors = pipeline
    coursedir = CourseDirectory(config=config)
    coursedir.assignment_id = job.assignment
    coursedir.student_id = job.student
    converter = Autograde(coursedir=coursedir, config=config)
    converter.force = True
    collect = _Collect()
    converter.log.addHandler(collect)
    converter.log.setLevel(logging.WARNING)
    result = {"student": job.student, "error": None, "log": collect.messages}
    try:
        converter.start()
    except Exception as e:  # nbgrader wraps every failure of the submission in NbGraderException
        result["error"] = str(e)
    finally:
        converter.log.removeHandler(collect)
    if result["error"] is None:
        result.update(read_grades(db, job))
        result["autograded"] = str(job_dir / "course" / "autograded" / job.student / job.assignment
                                   / f"{job.notebook}.ipynb")
        # the feedback page too, while we are here (it runs no student code); if this
        # fails, the grader makes the page later
        try:
            feedback_converter(course_config(job_dir / "course", db), coursedir).start()
            result["feedback"] = str(job_dir / "course" / "feedback" / job.student / job.assignment
                                     / f"{job.notebook}.html")
        except Exception as e:
            collect.messages.append(f"feedback not made by the worker: {e}")
    (job_dir / "result.json").write_text(json.dumps(result, indent=1))
    return result


def serve() -> None:
    """Grade the job folders named on standard input, one per line; answer each with 'done'."""
    skip_iri_grammar()
    # answers go to a private copy of stdout; whatever else writes to stdout (nbgrader, the
    # kernels this process starts) goes to stderr, the log, and cannot garble an answer
    reply = os.fdopen(os.dup(1), "w")
    os.dup2(2, 1)
    for line in sys.stdin:
        try:
            run(Path(line.strip()))
        except Exception as e:  # recorded for the grader; the worker carries on
            Path(line.strip(), "result.json").write_text(json.dumps({"error": f"grader error: {e}", "log": []}))
        print("done", file=reply, flush=True)


# --- the client: what the grader runs ----------------------------------------------------------

@dataclass
class Workspace:
    """The private work area of one grading run: where job folders are made, and from what."""

    root: Path  # job folders go in root/<folder>/<student>
    released_nb: Path  # the students' version of the notebook (for the locked-cell check)
    source_nb: Path  # the instructor notebook
    template_db: Path  # the release's gradebook, copied into every job folder

    def prepare(self, sub: Submission, job: Job, folder: str = "jobs") -> Path | None:
        """Stage ``sub`` into its own job folder; None if there is nothing to grade."""
        job_dir = Path(self.root) / folder / sub.student
        target = job_dir / "course" / "submitted" / sub.student / job.assignment / f"{job.notebook}.ipynb"
        if sub.path is not None and sub.problem is None:
            stage(sub, target)
        if sub.problem is not None:
            return None
        sub.flags += tamper.check_locked_cells(target, self.released_nb, self.source_nb)
        sub.flags += tamper.scan_code(target)
        (job_dir / "db").mkdir(parents=True)
        self.reset_gradebook(job_dir)
        job.save(job_dir / "job.json")
        return job_dir

    def reset_gradebook(self, job_dir: Path) -> None:
        (Path(job_dir) / "db" / "gradebook.db").write_bytes(Path(self.template_db).read_bytes())


WALL_CLOCK = "stopped at the time limit for a whole submission"


@dataclass
class SubmissionResult:
    """What grading one submission gave, as plain data (it may come from another machine).

    ``failure`` says why there are no scores (the kernel died, the wall-clock limit, a grader
    error); otherwise ``grades`` and ``comments`` are nbgrader's, ``autograded`` and
    ``feedback`` are the graded notebook (JSON) and its page (HTML, if the worker made it),
    and ``flags``, ``notes``, ``timeouts`` and ``cells`` are what the graded notebook shows
    (tamper.read_autograded). ``timeouts`` also holds a wall-clock stop.
    """

    student: str
    notebook: str
    seconds: float = 0.0
    failure: str | None = None
    grades: dict = field(default_factory=dict)
    comments: dict = field(default_factory=dict)
    log: list = field(default_factory=list)
    autograded: str | None = None
    feedback: str | None = None
    flags: list = field(default_factory=list)
    notes: list = field(default_factory=list)
    timeouts: list = field(default_factory=list)
    cells: dict = field(default_factory=dict)


class WorkerProcess:
    """A worker process (``serve`` above) grading jobs; replaced when it is killed or dies."""

    def __init__(self, log: Path):
        self.log, self.proc = log, None

    def start(self) -> None:
        with open(self.log, "ab") as log:
            self.proc = subprocess.Popen([sys.executable, "-m", "pgcourse.grading.worker"],
                                         stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=log,
                                         text=True, start_new_session=True)

    def run(self, job_dir: Path, timeout: float) -> tuple[dict | None, str | None]:
        """Grade ``job_dir``: (the worker's result, None) or (None, why it failed)."""
        if self.proc is None or self.proc.poll() is not None:
            self.start()
        self.proc.stdin.write(f"{job_dir}\n")
        self.proc.stdin.flush()
        ready, _, _ = select.select([self.proc.stdout], [], [], timeout)
        if not ready:
            self.kill()
            return None, f"{WALL_CLOCK} ({timeout:g} s)"
        if self.proc.stdout.readline().strip() != "done":
            self.kill()
            return None, "grader error: the worker process died; see the log"
        result = json.loads((Path(job_dir) / "result.json").read_text())
        if result.get("error"):
            return None, explain_failure(result)
        return result, None

    def kill(self) -> None:
        os.killpg(self.proc.pid, signal.SIGKILL)  # its kernel dies with it (PR_SET_PDEATHSIG)
        self.proc.wait()
        self.proc = None

    def close(self) -> None:
        if self.proc is not None:
            self.proc.stdin.close()
            self.proc.wait()


def explain_failure(result: dict) -> str:
    log = "\n".join(result.get("log", []))
    if "Kernel died" in log or "DeadKernelError" in log:
        return "the kernel died while running the notebook (os._exit, a crash, or memory exhausted)"
    if "UnresponsiveKernelError" in log or "unresponsive" in log:
        return "the kernel stopped responding and could not be interrupted"
    last = [line for line in log.splitlines() if line.strip()][-1:] or [result["error"]]
    return "grader error: " + last[0][:300]


def grade_one(job_dir: Path | str, timeout: float, worker: WorkerProcess | None = None) -> SubmissionResult:
    """Grade the prepared job folder ``job_dir``, stopped after ``timeout`` seconds of wall clock.

    Without ``worker``, a worker process is started for this one submission (and its log is
    ``job_dir/worker.log``); with one, it is reused.
    """
    job_dir = Path(job_dir)
    job = Job.load(job_dir / "job.json")
    own = worker is None
    worker = worker or WorkerProcess(job_dir / "worker.log")
    start = time.monotonic()
    try:
        result, failure = worker.run(job_dir, timeout)
    finally:
        if own:
            worker.close()
    done = SubmissionResult(job.student, job.notebook, seconds=time.monotonic() - start, failure=failure)
    if failure:
        done.timeouts = [failure] if failure.startswith(WALL_CLOCK) else []
        return done
    found = tamper.read_autograded(Path(result["autograded"]))
    done.grades, done.comments, done.log = result["grades"], result["comments"], result.get("log", [])
    done.autograded = Path(result["autograded"]).read_text(encoding="utf-8")
    if result.get("feedback"):
        done.feedback = Path(result["feedback"]).read_text(encoding="utf-8")
    done.flags, done.notes, done.timeouts, done.cells = found.flags, found.notes, found.timeouts, found.cells
    return done


def grade_many(job_dirs: list[Path], jobs: int, timeout: float, logs: Path, name: str):
    """Grade ``job_dirs`` ``jobs`` at a time (a progress bar called ``name``); yield each
    SubmissionResult as it is done. Each worker process serves many job folders."""
    import queue
    from concurrent.futures import ThreadPoolExecutor, as_completed

    from ..progress import progress

    idle = queue.Queue()
    for i in range(max(1, min(jobs, len(job_dirs)))):
        idle.put(WorkerProcess(Path(logs) / f"worker-{i}.log"))

    def one(job_dir):
        worker = idle.get()
        try:
            return grade_one(job_dir, timeout, worker)
        finally:
            idle.put(worker)

    try:
        with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
            futures = [pool.submit(one, job_dir) for job_dir in job_dirs]
            for future in progress(as_completed(futures), total=len(futures), desc=name):
                yield future.result()
    finally:
        while not idle.empty():
            idle.get().close()


if __name__ == "__main__":
    serve()
