"""Time limits that do not depend on how busy the machine is.

A fixed limit per cell (say 30 s) is unfair twice over: a training test that takes 12 s on an
idle machine takes 40 s with every core busy, and whether the cores are busy depends on what
else is being graded. So each grading run first measures the instructor notebook (a
*reference run*, through the same sandboxed autograde as the students, as many copies at once
as submissions will be graded at once) and gives every cell

    limit(cell) = max(default, FACTOR x the instructor's time for that cell)

A cell the instructor notebook does not have (a student's own cell) gets the default. A
submission in which a cell still ran over its limit is graded again after the parallel pass,
alone, with every limit doubled (:data:`RERUN_FACTOR`); only what that run gives counts, and
a cell that ran over again is ``flagged`` with its name, its limit and the time it took.

Cells are named by their nbgrader ``grade_id`` or, for cells without one, their cell id
(kept by the release, so a student's copy has the same ids as the instructor's).

A measurement is used again, instead of a new reference run, when it is at most
:data:`REUSE_HOURS` old and has the same key: the instructor notebook's SHA-256, this machine
(host name, usable cores, architecture: :func:`this_machine`), the ``--jobs`` level and the
limits asked for; and when it ran at least as many copies at once as this run grades
submissions at once, and the instructor notebook scored full marks in it. So one late
submission gets the limits its classmates got, without paying for a reference run, and a
measurement is never carried to another machine, other solutions or a heavier load. Each row
of grades.csv names the measurement its limits came from (:meth:`Reference.label`).
"""

from __future__ import annotations

import hashlib
from dataclasses import asdict, dataclass, field
from datetime import datetime, timezone
from pathlib import Path

FACTOR = 4  # limit = FACTOR x the instructor's time for the cell (at least the default)
RERUN_FACTOR = 2  # a submission that ran over is graded again alone with limits this much larger
REUSE_HOURS = 24  # a reference measurement this recent, with the same key, is used again


def cell_key(cell) -> str | None:
    """The name a cell's time limit is filed under: its grade_id, else its cell id."""
    return cell.get("metadata", {}).get("nbgrader", {}).get("grade_id") or cell.get("id")


def limit_for(cell, limits: dict, default: float) -> float:
    return float(limits.get(cell_key(cell), default))


def seconds_of(cell) -> float | None:
    """How long the cell ran (nbclient's timing metadata: execute_input to execute_reply)."""
    execution = cell.get("metadata", {}).get("execution", {})
    start = execution.get("iopub.execute_input") or execution.get("iopub.status.busy")
    end = execution.get("shell.execute_reply") or execution.get("iopub.status.idle")
    if not (start and end):
        return None
    parse = lambda s: datetime.fromisoformat(s.replace("Z", "+00:00"))  # noqa: E731
    return max(0.0, (parse(end) - parse(start)).total_seconds())


def cell_times(nb) -> dict[str, float]:
    """{cell name: seconds} for the code cells of an executed notebook."""
    times = {}
    for cell in nb.cells:
        seconds = seconds_of(cell) if cell.cell_type == "code" else None
        if seconds is not None and cell_key(cell):
            times[cell_key(cell)] = seconds
    return times


def limits_from_reference(runs: list[dict[str, float]], default: float, factor: float = FACTOR) -> dict[str, float]:
    """Per-cell limits from the cell times of one or more reference runs (the slowest counts)."""
    slowest = {}
    for times in runs:
        for key, seconds in times.items():
            slowest[key] = max(seconds, slowest.get(key, 0.0))
    return {key: float(max(default, round(factor * seconds, 1))) for key, seconds in slowest.items()}


@dataclass
class Reference:
    """What the reference run of the instructor notebook measured."""

    copies: int = 0
    seconds: float = 0.0  # the slowest copy, whole submission
    times: dict = field(default_factory=dict)  # cell name -> the slowest copy's seconds
    limits: dict = field(default_factory=dict)  # cell name -> limit for the students
    submission_timeout: float = 0.0
    problems: list[str] = field(default_factory=list)  # the instructor notebook did not score full marks
    key: dict = field(default_factory=dict)  # what it was measured for (reference_key)
    measured_at: str = ""  # ISO 8601, UTC
    reused: bool = False  # taken from an earlier run, not measured in this one (not stored)

    def as_dict(self) -> dict:
        return {k: v for k, v in asdict(self).items() if k != "reused"}

    def label(self) -> str:
        """Which measurement this is, as grades.csv names it."""
        return (f"reference run of {self.measured_at} on {self.key.get('machine', '?')}, "
                f"{self.copies} at once")


def this_machine() -> str:
    """The machine a measurement belongs to: host name, cores this process may use, architecture."""
    import os
    import platform

    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return f"{platform.node()} ({cores} cores, {platform.machine()})"


def reference_key(source_nb: Path, jobs: int, limits) -> dict:
    """What a measurement is filed under: the instructor notebook, this machine, --jobs, the limits."""
    return {"notebook": hashlib.sha256(Path(source_nb).read_bytes()).hexdigest(), "machine": this_machine(),
            "jobs": jobs, "limits": asdict(limits)}


def recent_reference(saved: dict, key: dict, copies: int, max_age_hours: float = REUSE_HOURS,
                     now: datetime | None = None) -> Reference | None:
    """The saved measurement (Reference.as_dict) if it may be used again (see the module
    docstring) for grading ``copies`` submissions at once under ``key``; else None."""
    if not saved or saved.get("key") != key or saved.get("problems") or saved.get("copies", 0) < copies:
        return None
    try:
        measured = datetime.fromisoformat(saved["measured_at"])
    except (KeyError, ValueError):
        return None
    age = ((now or datetime.now(timezone.utc)) - measured).total_seconds()
    if not 0 <= age <= max_age_hours * 3600:
        return None
    return Reference(**saved, reused=True)


def reference_for(saved: dict, workspace, job, jobs: int, copies: int, limits, logs,
                  max_age_hours: float = REUSE_HOURS) -> Reference:
    """A recent saved measurement with the same key, else a new one (:func:`measure_reference`)."""
    key = reference_key(workspace.source_nb, jobs, limits)
    reference = recent_reference(saved, key, copies, max_age_hours)
    if reference is None:
        reference = measure_reference(workspace, job, copies, limits, logs)
        reference.key = key
    return reference


def measure_reference(workspace, job, copies: int, limits, logs) -> Reference:
    """Grade the instructor notebook ``copies`` times at once; per-cell limits from its times.

    ``workspace`` is a worker.Workspace, ``job`` the students' worker.Job and ``limits`` the
    grade.Limits. The copies run as the students will (same sandbox, same number at once), so
    the times are those of this machine under this grading's own load. The reference gets
    generous limits itself: its purpose is to measure, and a slow instructor notebook is
    reported, not cut.
    """
    import nbformat

    from .collect import Submission
    from .worker import Job, grade_many

    reference = Reference(copies=copies, measured_at=datetime.now(timezone.utc).isoformat(timespec="seconds"))
    ref_job = Job(**{**job.__dict__, "cell_limits": {},
                     "cell_timeout": max(limits.cell_timeout, limits.submission_timeout)})
    job_dirs = []
    for i in range(copies):
        ref_job.student = f"reference-{i}"
        job_dirs.append(workspace.prepare(Submission(ref_job.student, path=workspace.source_nb), ref_job,
                                          folder="reference"))
    runs = []
    wall = max(limits.submission_timeout, 600)
    for result in grade_many(job_dirs, copies, wall, logs, "reference"):
        reference.seconds = max(reference.seconds, result.seconds)
        if result.failure:
            reference.problems.append(f"{result.student}: {result.failure}")
            continue
        runs.append(cell_times(nbformat.reads(result.autograded, as_version=4)))
        short = [f"{name} {g['auto_score']:g} of {g['max_score']:g}" for name, g in result.grades.items()
                 if not g["needs_manual_grade"] and g["auto_score"] is not None and g["auto_score"] < g["max_score"]]
        if short:
            reference.problems.append(f"{result.student}: the instructor notebook scored " + ", ".join(short))
    reference.problems = list(dict.fromkeys(reference.problems))
    for times in runs:
        for key, seconds in times.items():
            reference.times[key] = round(max(seconds, reference.times.get(key, 0.0)), 2)
    reference.limits = limits_from_reference(runs, limits.cell_timeout, limits.timeout_factor)
    reference.submission_timeout = max(limits.submission_timeout, round(limits.timeout_factor * reference.seconds))
    return reference
