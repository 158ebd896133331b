"""Autograde submissions, one after another: ``python -m pgcourse.grading.worker``.

The grader (grade.py) prepares a private folder for each submission::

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
"""

from __future__ import annotations

import json
import logging
import sys
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path


from .course import course_config, fast_gradebooks, feedback_converter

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
    import os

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
    import os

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


if __name__ == "__main__":
    serve()
