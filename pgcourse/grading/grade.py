"""``pgcourse grade``: autograde a class, each submission isolated, into a grade table and feedback.

::

    release the assignment into OUT/course (first run only)      classbook.ClassBook.open
    release it again into a private work folder: the template gradebook for the workers
    for each student folder (or each student in the LMS zip):    collect.py
        choose the notebook, stage a clean copy, check its locked cells and its code
    if anything is to be graded: the reference run                timing.py
        the instructor notebook, N copies at once, through the same autograde:
        per-cell time limits, and a check that it scores full marks
    for each new or changed submission, N at a time:             worker.py in its own process
        nbgrader autograde in a private course folder; the kernel runs in sandbox.py
        stopped at the wall-clock limit; its scores come back as JSON
    each submission that ran over a time limit: graded again, alone, with doubled limits
    record every outcome in the class gradebook (this thread only)
    write the feedback pages, grades.csv and the class report; print a summary

Re-running grades only students whose staged notebook changed (or all, with ``redo``);
everything else is kept from the earlier runs, manual grades included.
"""

from __future__ import annotations

import json
import os
import queue
import select
import signal
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path

from . import tamper
from .classbook import ClassBook
from .collect import ZIP_PATTERN, Submission, find_submissions, stage, unzip_submissions
from .course import generate
from .timing import FACTOR, RERUN_FACTOR, limits_from_reference
from .worker import Job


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


@dataclass
class Reference:
    """What the reference run of the instructor notebook measured (timing.py)."""

    copies: int = 0
    seconds: float = 0.0  # the slowest copy, whole submission
    times: dict = field(default_factory=dict)  # cell name -> the slowest copy's seconds
    limits: dict = field(default_factory=dict)  # cell name -> limit for the students
    submission_timeout: float = 0.0
    problems: list[str] = field(default_factory=list)  # the instructor notebook did not score full marks

    def as_dict(self) -> dict:
        return dict(self.__dict__)


def default_jobs() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


class Worker:
    """A worker process (worker.py) serving jobs; replaced when it is killed or dies."""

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
            return None, f"stopped at the time limit for a whole submission ({timeout:g} s)"
        if self.proc.stdout.readline().strip() != "done":
            self.kill()
            return None, "grader error: the worker process died; see the log"
        result = json.loads((job_dir / "result.json").read_text())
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


def prepare(sub: Submission, released_nb: Path, source_nb: Path, work: Path, assignment: str,
            notebook: str, template_db: Path, job: Job, folder: str = "jobs") -> Path | None:
    """Stage ``sub`` into its own job folder; None if there is nothing to grade."""
    job_dir = work / folder / sub.student
    target = job_dir / "course" / "submitted" / sub.student / assignment / f"{notebook}.ipynb"
    if sub.path is not None and sub.problem is None:
        stage(sub, target)
    if sub.problem is not None:
        return None
    sub.flags += tamper.check_locked_cells(target, released_nb, source_nb)
    sub.flags += tamper.scan_code(target)
    (job_dir / "db").mkdir(parents=True)
    (job_dir / "db" / "gradebook.db").write_bytes(template_db.read_bytes())
    job.save(job_dir / "job.json")
    return job_dir


def grade(submissions, assignment: str, out, solutions="solutions", jobs: int | None = None,
          redo: bool = False, limits: Limits = Limits(), zip_pattern: str = ZIP_PATTERN,
          echo=print) -> list[dict]:
    """Grade ``submissions`` (a folder or an LMS zip) for ``assignment`` into ``out``.

    Writes ``out/grades.csv``, ``out/feedback/<student>.html`` and ``out/report.html``, keeps
    the class's nbgrader course folder in ``out/course`` and returns the rows of the grade table.
    """
    from .report import text_summary, write_report

    submissions, out, solutions = Path(submissions).resolve(), Path(out).resolve(), Path(solutions).resolve()
    if not submissions.exists():
        raise FileNotFoundError(f"{submissions}: no such folder or zip file")
    if not any((solutions / assignment).glob("*.ipynb")):
        from .course import assignment_names

        known = assignment_names(solutions) if solutions.is_dir() else []
        raise FileNotFoundError(f"no instructor notebook for {assignment!r} in {solutions}; "
                                f"the assignments there: {', '.join(known) or 'none'}")
    out.mkdir(parents=True, exist_ok=True)
    os.chmod(out, 0o700)  # other students' grades and code: for the instructor only
    book = ClassBook(out / "course", assignment)
    book.open(solutions, restart=redo)
    notebook, _ = book.notebook_cells()
    jobs = jobs or default_jobs()
    started = time.monotonic()
    reference = None
    with tempfile.TemporaryDirectory(prefix="pgcourse-grade-") as tmp:
        work = Path(tmp)
        os.chmod(work, 0o700)
        released = generate(book.root / "source", assignment, work / "release", work / "template.db")
        if submissions.is_file():
            root = unzip_submissions(submissions, assignment, released, work, zip_pattern)
        else:
            root = submissions
        job = Job("", assignment, notebook, cell_timeout=limits.cell_timeout, memory_mb=limits.memory_mb,
                  max_output_chars=limits.max_output_chars, fence=can_fence(),
                  hide=hidden_paths([solutions, submissions, out, work]))
        source_nb = book.root / "source" / assignment / f"{notebook}.ipynb"
        subs = find_submissions(root, assignment, notebook)
        todo, outcomes = [], []
        for sub in subs:
            job.student = sub.student
            job_dir = prepare(sub, released / f"{notebook}.ipynb", source_nb,
                              work, assignment, notebook, work / "template.db", job)
            known = book.students.get(sub.student, {})
            if not redo and known and known.get("digest") == sub.digest:
                continue  # graded before, same notebook
            if job_dir is None:
                outcome = Outcome(sub.student, "failed", [sub.problem, *sub.flags, *sub.notes])
                book.record(sub.student, outcome.status, outcome.reasons, sub.digest, 0.0, None)
                outcomes.append(outcome)
            else:
                todo.append((sub, job_dir))
        if todo:
            logs = out / "course" / "logs"
            logs.mkdir(parents=True, exist_ok=True)
            reference = measure_reference(source_nb, released / f"{notebook}.ipynb", work, job,
                                          min(jobs, len(todo)), limits, logs)
            book.save_reference(reference.as_dict())
            job.cell_limits = reference.limits
            for sub, job_dir in todo:
                job.student = sub.student
                job.save(job_dir / "job.json")
            outcomes += run_all(todo, book, jobs, reference.submission_timeout, out, work / "template.db")
        book.feedback(out / "feedback")
    rows = book.export(out / "grades.csv")
    text = summary(outcomes, rows, len(subs), time.monotonic() - started, job, reference)
    write_report(book, rows, out / "report.html")
    echo(text + "\n" + text_summary(book, rows) + f"\nclass report: {out / 'report.html'}")
    return rows


def measure_reference(source_nb: Path, released_nb: Path, work: Path, job: Job, copies: int, limits: Limits,
                      logs: Path) -> Reference:
    """Grade the instructor notebook ``copies`` times at once; per-cell limits from its times.

    The copies run as the students will (same sandbox, same number at once), so the times are
    those of this machine under this grading's own load. The reference gets generous limits
    itself: its purpose is to measure, and a slow instructor notebook is reported, not cut.
    """
    from .timing import cell_times

    reference = Reference(copies=copies)
    ref_job = Job(**{**job.__dict__, "cell_limits": {},
                     "cell_timeout": max(limits.cell_timeout, limits.submission_timeout)})
    items = []
    for i in range(copies):
        sub = Submission(f"reference-{i}", path=source_nb)
        ref_job.student = sub.student
        job_dir = prepare(sub, released_nb, source_nb, work, job.assignment, job.notebook,
                          work / "template.db", ref_job, folder="reference")
        items.append((sub, job_dir))
    runs = []
    wall = max(limits.submission_timeout, 600)
    for sub, result, failure, seconds in run_pass(items, copies, wall, logs, "reference"):
        reference.seconds = max(reference.seconds, seconds)
        if failure:
            reference.problems.append(f"{sub.student}: {failure}")
            continue
        import nbformat

        runs.append(cell_times(nbformat.read(result["autograded"], as_version=4)))
        short = [f"{name} {g['auto_score']:g} of {g['max_score']:g}" for name, g in result["grades"].items()
                 if not g["needs_manual_grade"] and g["auto_score"] is not None and g["auto_score"] < g["max_score"]]
        if short:
            reference.problems.append(f"{sub.student}: the instructor notebook scored " + ", ".join(short))
    reference.problems = list(dict.fromkeys(reference.problems))
    for times in runs:
        for key, seconds in times.items():
            reference.times[key] = round(max(seconds, reference.times.get(key, 0.0)), 2)
    reference.limits = limits_from_reference(runs, limits.cell_timeout, limits.timeout_factor)
    reference.submission_timeout = max(limits.submission_timeout, round(limits.timeout_factor * reference.seconds))
    return reference


def run_pass(items, jobs: int, timeout: float, logs: Path, name: str):
    """Grade ``items`` [(sub, job_dir)] ``jobs`` at a time; yield (sub, result, failure, seconds)."""
    from ..progress import progress

    idle = queue.Queue()
    for i in range(max(1, min(jobs, len(items)))):
        idle.put(Worker(logs / f"worker-{i}.log"))

    def one(item):
        sub, job_dir = item
        worker = idle.get()
        try:
            start = time.monotonic()
            result, failure = worker.run(job_dir, timeout)
            return sub, result, failure, time.monotonic() - start
        finally:
            idle.put(worker)

    try:
        with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
            futures = [pool.submit(one, item) for item in items]
            for future in progress(as_completed(futures), total=len(futures), desc=name):
                yield future.result()
    finally:
        while not idle.empty():
            idle.get().close()


def ran_over(result, failure) -> list[str]:
    """The time limits a grading hit: cells (from the graded notebook) or the whole submission."""
    if failure:
        return [failure] if failure.startswith("stopped at the time limit") else []
    return tamper.read_autograded(Path(result["autograded"])).timeouts


def again_alone(job_dir: Path, template_db: Path) -> None:
    """Reset ``job_dir`` for a second grading with every time limit multiplied by RERUN_FACTOR."""
    import shutil

    job = Job.load(job_dir / "job.json")
    job.cell_timeout *= RERUN_FACTOR
    job.cell_limits = {k: v * RERUN_FACTOR for k, v in job.cell_limits.items()}
    job.save(job_dir / "job.json")
    (job_dir / "db" / "gradebook.db").write_bytes(template_db.read_bytes())
    for folder in ("autograded", "feedback"):
        shutil.rmtree(job_dir / "course" / folder, ignore_errors=True)
    (job_dir / "result.json").unlink(missing_ok=True)


def run_all(todo, book: ClassBook, jobs: int, submission_timeout: float, out: Path, template_db: Path) -> list[Outcome]:
    """Grade ``todo`` ``jobs`` at a time, then again alone what ran over a time limit; record
    each outcome from this thread."""
    logs = out / "course" / "logs"
    job_dirs = {sub.student: job_dir for sub, job_dir in todo}
    first = {sub.student: (sub, job_dirs[sub.student], result, failure, seconds)
             for sub, result, failure, seconds in run_pass(todo, jobs, submission_timeout, logs, "grading")}
    graded = dict(first)
    over = {student: ran_over(result, failure) for student, (_, _, result, failure, _) in first.items()}
    again = [(sub, job_dir) for student, (sub, job_dir, *_rest) in first.items() if over[student]]
    for sub, job_dir in again:
        again_alone(job_dir, template_db)
    notes = {}
    if again:
        for sub, result, failure, seconds in run_pass(again, 1, submission_timeout * RERUN_FACTOR, logs, "again alone"):
            still = ran_over(result, failure)
            before = "; ".join(over[sub.student])
            if still:
                notes[sub.student] = ("flag", f"time limit: {'; '.join(still)}, when graded again alone with "
                                              f"{RERUN_FACTOR}x the limits (in the parallel pass: {before})")
            else:
                notes[sub.student] = ("note", f"ran over a time limit in the parallel pass ({before}); graded "
                                              f"again alone with {RERUN_FACTOR}x the limits: no limit reached")
            graded[sub.student] = (sub, job_dirs[sub.student], result, failure, seconds)
    outcomes = []
    for student in sorted(graded):
        sub, _, result, failure, seconds = graded[student]
        reasons = [*sub.flags, *sub.notes]
        timeouts, cells = [], {}
        kind, text = notes.get(student, (None, None))
        if failure:
            status, reasons = "failed", [text if kind == "flag" else failure, *reasons]
        else:
            (logs / f"{sub.student}.log").write_text("\n".join(result.get("log", [])))
            found = tamper.read_autograded(Path(result["autograded"]))
            reasons += found.flags + found.notes
            timeouts, cells = found.timeouts, found.cells
            if text:
                reasons.append(text)
            status = "flagged" if sub.flags or found.flags or kind == "flag" else "graded"
        book.record(sub.student, status, reasons, sub.digest, seconds, result, cells=cells)
        outcomes.append(Outcome(sub.student, status, reasons, seconds, timeouts, cells))
    return outcomes


def can_fence() -> bool:
    """Whether kernels can be fenced off here: root, allowed to make namespaces."""
    if os.geteuid() != 0:
        return False
    sandbox = Path(__file__).with_name("sandbox.py")
    return subprocess.run([sys.executable, "-I", str(sandbox), "--probe"], capture_output=True).returncode == 0


def hidden_paths(paths) -> list[str]:
    """The folders to cover in the kernel's view of the file system.

    The given ones (solutions, submissions, output, work area) and, when pgcourse runs from
    a checkout of the course (``pip install -e``), the whole checkout: its ``.git`` holds
    every version of the solutions. The sandbox gives back the package and the Python
    environment inside it.
    """
    folders = [Path(p).resolve() for p in paths]
    checkout = Path(__file__).resolve().parents[2]
    if (checkout / "pyproject.toml").exists():
        folders.append(checkout)
    return sorted({str(p.parent if p.is_file() else p) for p in folders})


def summary(outcomes: list[Outcome], rows: list[dict], n_students: int, seconds: float, job: Job,
            reference: Reference | None = None) -> str:
    counts = {s: sum(r["status"] == s for r in rows) for s in ("graded", "flagged", "failed")}
    lines = [f"{len(outcomes)} of {n_students} submissions graded in this run ({seconds:.1f} s); "
             f"class total: {counts['graded']} graded, {counts['flagged']} flagged, {counts['failed']} failed."]
    if reference is not None:
        raised = {k: v for k, v in reference.limits.items() if v > job.cell_timeout}
        lines.append(f"time limits: measured on the instructor notebook ({reference.copies} at once, "
                     f"{reference.seconds:.1f} s): {job.cell_timeout:g} s per cell"
                     + (", " + ", ".join(f"{k} {v:g} s" for k, v in raised.items()) if raised else "")
                     + f"; {reference.submission_timeout:g} s per submission")
        for problem in reference.problems:
            lines.append(f"  WARNING reference run: {problem} (fix solutions/: its own tests fail here)")
    for o in sorted(outcomes, key=lambda o: o.student):
        if o.status != "graded":
            lines.append(f"  {o.status:<8} {o.student}: {'; '.join(o.reasons)}")
    over = [(o.student, r) for o in outcomes for r in o.reasons if "time limit" in r and o.status == "graded"]
    for student, reason in over:
        lines.append(f"  timeout  {student}: {reason}")
    slow = sorted((o for o in outcomes if o.seconds), key=lambda o: -o.seconds)[:3]
    if slow:
        lines.append("slowest: " + ", ".join(f"{o.student} {o.seconds:.1f} s" for o in slow))
    if not job.fence:
        lines.append("note: student code ran as this user and could read this user's files: the "
                     "fence needs root and namespaces (see README, For instructors).")
    return "\n".join(lines)
