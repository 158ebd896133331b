"""``pgcourse grade``: autograde a class, each submission isolated, into a grade table and feedback.

::

    release the assignment into OUT/course (first run only)      classbook.ClassBook.open
    release it again into a private work folder: the template gradebook for the workers
    for each student folder (or each student in the LMS zip):    collect.py
        choose the notebook, stage a clean copy into a job folder,   worker.Workspace.prepare
        check its locked cells and its code                          tamper.py
    if anything is to be graded: the reference run                timing.measure_reference
        the instructor notebook, N copies at once, through the same autograde:
        per-cell time limits, and a check that it scores full marks
    for each new or changed submission, N at a time:             worker.grade_one
        nbgrader autograde in a private course folder, in a worker process; the kernel runs
        in sandbox.py, stopped at the wall-clock limit; a SubmissionResult comes back
    each submission that ran over a time limit: graded again, alone, with doubled limits
    record every outcome in the class gradebook (this thread only)
    write the feedback pages, grades.csv and the class report;   report.py
    print a summary

Re-running grades only students whose staged notebook changed (or all, with ``redo``);
everything else is kept from the earlier runs, manual grades included.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from .classbook import ClassBook, Layout
from .collect import ZIP_PATTERN, Submission, find_submissions, unzip_submissions
from .course import generate
from .report import run_summary, text_summary, write_report
from .sandbox import can_fence, hidden_paths
from .timing import FACTOR, RERUN_FACTOR, REUSE_HOURS, reference_for
from .worker import Job, SubmissionResult, Workspace, grade_many


@dataclass
class Limits:
    """Per-submission limits (seconds, megabytes, characters)."""

    cell_timeout: float = 30  # the least time a cell gets; see timing.py for the rest
    submission_timeout: float = 600  # the whole submission, kernel start to scores (at least)
    memory_mb: int = 4096  # address space of the kernel (one with torch loaded maps about 1 GB)
    max_output_chars: int = 20_000  # per cell, in the graded notebook and the feedback
    timeout_factor: float = FACTOR  # a cell's limit: this many times the instructor's time for it


@dataclass
class Outcome:
    student: str
    status: str  # graded, flagged or failed
    reasons: list[str] = field(default_factory=list)
    seconds: float = 0.0
    timeouts: list[str] = field(default_factory=list)  # limits hit in the grading that counts
    cells: dict = field(default_factory=dict)


def default_jobs() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def grade(submissions, assignment: str, out, solutions="solutions", jobs: int | None = None,
          redo: bool = False, limits: Limits = Limits(), zip_pattern: str = ZIP_PATTERN,
          reuse_reference_hours: float = REUSE_HOURS, echo=print, scheduler: str | None = None) -> list[dict]:
    """Grade ``submissions`` (a folder or an LMS zip) for ``assignment`` into ``out``.

    With ``scheduler`` (a Dask scheduler's address or scheduler file) each submission is a
    task on that cluster, its limits measured on the worker that grades it (cluster.py);
    without, they are graded here, ``jobs`` at a time.

    Writes the output folder classbook.py lays out (``for-students/``, the one folder to send;
    ``grades.csv``, ``report.html`` and ``instructor/``, never to be shared) and returns the
    rows of the grade table. A reference measurement at most ``reuse_reference_hours`` old with
    the same key is used again (timing.py; 0: always measure).
    """
    submissions, out, solutions = Path(submissions).resolve(), Path(out).resolve(), Path(solutions).resolve()
    check_inputs(submissions, assignment, solutions)
    out.mkdir(parents=True, exist_ok=True)
    os.chmod(out, 0o700)  # other students' grades and code: for the instructor only
    layout = Layout(out)
    layout.adopt_old_layout()
    book = ClassBook(layout.instructor, assignment)
    book.open(solutions, restart=redo)
    notebook, _ = book.notebook_cells()
    jobs = jobs or default_jobs()
    started = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="pgcourse-grade-") as tmp:
        work = Path(tmp)
        os.chmod(work, 0o700)
        released = generate(book.root / "source", assignment, work / "release", work / "template.db")
        space = Workspace(work, released / f"{notebook}.ipynb", book.root / "source" / assignment / f"{notebook}.ipynb",
                          work / "template.db")
        root = unzip_submissions(submissions, assignment, released, work, zip_pattern) if submissions.is_file() else submissions
        job = Job("", assignment, notebook, cell_timeout=limits.cell_timeout, memory_mb=limits.memory_mb,
                  max_output_chars=limits.max_output_chars, fence=can_fence(),
                  hide=hidden_paths([solutions, submissions, out, work]))
        subs = find_submissions(root, assignment, notebook)
        todo, outcomes = stage_all(subs, book, space, job, redo)
        reference, workers = None, {}
        if todo and scheduler:
            from .cluster import run_all as run_on_cluster

            done, workers = run_on_cluster(todo, book, scheduler, job, limits, space)
            outcomes += done
            job.fence = all(w["fence"] for w in workers.values())
        elif todo:
            layout.logs.mkdir(parents=True, exist_ok=True)
            reference = reference_for(book.reference, space, job, jobs, min(jobs, len(todo)), limits, layout.logs,
                                      reuse_reference_hours)
            book.save_reference(reference.as_dict())
            job.cell_limits = reference.limits
            for sub, job_dir in todo:
                job.student = sub.student
                job.save(job_dir / "job.json")
            outcomes += run_all(todo, book, jobs, reference, layout.logs, space)
        book.feedback(layout.for_students)
    rows = book.export(layout.grades)
    write_report(book, rows, layout.report)
    summary = run_summary(outcomes, rows, len(subs), time.monotonic() - started, job, reference)
    for name, worker in sorted(workers.items()):
        summary += f"\nworker {name}: time limits {worker['time_limits']}"
        summary += "".join(f"\n  WARNING reference run on {name}: {p}" for p in worker["problems"])
    echo(summary + "\n" + text_summary(book, rows) + f"\nclass report: {layout.report}\n"
         + f"send to the students: {layout.for_students}/ (each their own <student>.html, with the mathjax/ "
           f"folder beside it); nothing else: {layout.instructor}/ holds the hidden tests")
    return rows


def check_inputs(submissions: Path, assignment: str, solutions: Path) -> None:
    """Raise FileNotFoundError, saying what there is, if either input is missing."""
    if not submissions.exists():
        raise FileNotFoundError(f"{submissions}: no such folder or zip file")
    if not any((solutions / assignment).glob("*.ipynb")):
        from .course import assignment_names

        known = assignment_names(solutions) if solutions.is_dir() else []
        raise FileNotFoundError(f"no instructor notebook for {assignment!r} in {solutions}; "
                                f"the assignments there: {', '.join(known) or 'none'}")


def stage_all(subs: list[Submission], book: ClassBook, space: Workspace, job: Job, redo: bool):
    """Stage every submission; ([(sub, job folder)] to grade, [Outcome] of those that cannot be).

    A submission whose staged notebook is the one graded before is skipped (unless ``redo``).
    """
    todo, outcomes = [], []
    for sub in subs:
        job.student = sub.student
        job_dir = space.prepare(sub, job)
        known = book.students.get(sub.student, {})
        if not redo and known and known.get("digest") == sub.digest:
            continue  # graded before, same notebook
        if job_dir is None:
            outcome = Outcome(sub.student, "failed", [sub.problem, *sub.flags, *sub.notes])
            book.record(sub.student, outcome.status, outcome.reasons, sub.digest)
            outcomes.append(outcome)
        else:
            todo.append((sub, job_dir))
    return todo, outcomes


def again_alone(job_dir: Path, space: Workspace) -> None:
    """Reset ``job_dir`` for a second grading with every time limit multiplied by RERUN_FACTOR."""
    job = Job.load(job_dir / "job.json")
    job.cell_timeout *= RERUN_FACTOR
    job.cell_limits = {k: v * RERUN_FACTOR for k, v in job.cell_limits.items()}
    job.save(job_dir / "job.json")
    space.reset_gradebook(job_dir)
    for folder in ("autograded", "feedback"):
        shutil.rmtree(job_dir / "course" / folder, ignore_errors=True)
    (job_dir / "result.json").unlink(missing_ok=True)


def run_all(todo, book: ClassBook, jobs: int, reference, logs: Path, space: Workspace) -> list[Outcome]:
    """Grade ``todo`` [(sub, job folder)] ``jobs`` at a time under the limits of ``reference``
    (a timing.Reference), then again alone what ran over a time limit; record each outcome
    from this thread."""
    submission_timeout = reference.submission_timeout
    subs = {sub.student: sub for sub, _ in todo}
    job_dirs = {sub.student: job_dir for sub, job_dir in todo}
    graded = {r.student: r for r in grade_many(list(job_dirs.values()), jobs, submission_timeout, logs, "grading")}
    over = {student: r.timeouts for student, r in graded.items() if r.timeouts}
    for student in over:
        again_alone(job_dirs[student], space)
    notes = {}
    again = grade_many([job_dirs[s] for s in over], 1, submission_timeout * RERUN_FACTOR, logs, "again alone") if over else []
    for result in again:
        before = "; ".join(over[result.student])
        if result.timeouts:
            notes[result.student] = ("flag", f"time limit: {'; '.join(result.timeouts)}, when graded again alone "
                                             f"with {RERUN_FACTOR}x the limits (in the parallel pass: {before})")
        else:
            notes[result.student] = ("note", f"ran over a time limit in the parallel pass ({before}); graded "
                                             f"again alone with {RERUN_FACTOR}x the limits: no limit reached")
        graded[result.student] = result
    outcomes = []
    for student in sorted(graded):
        outcome = judge(subs[student], graded[student], *notes.get(student, (None, None)))
        if not graded[student].failure:
            (logs / f"{student}.log").write_text("\n".join(graded[student].log))
        book.record(student, outcome.status, outcome.reasons, subs[student].digest, graded[student],
                    time_limits=reference.label())
        outcomes.append(outcome)
    return outcomes


def judge(sub: Submission, result: SubmissionResult, kind: str | None, text: str | None) -> Outcome:
    """The status and reasons of one graded submission; ``kind`` and ``text`` are the note of a
    second grading alone ("flag": it ran over again, "note": it did not)."""
    reasons = [*sub.flags, *sub.notes]
    if result.failure:
        return Outcome(sub.student, "failed", [text if kind == "flag" else result.failure, *reasons], result.seconds)
    reasons += result.flags + result.notes + ([text] if text else [])
    status = "flagged" if sub.flags or result.flags or kind == "flag" else "graded"
    return Outcome(sub.student, status, reasons, result.seconds, result.timeouts, result.cells)
