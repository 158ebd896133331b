"""The output folder of a graded class, and its nbgrader course folder: one gradebook, written from one place.

::

    OUT/for-students/<student>.html    each student's feedback page: the one folder to send,
    OUT/for-students/mathjax/          with the MathJax copy the pages load (feedback.py)
    OUT/grades.csv                     the grade table (grades_csv.py)
    OUT/report.html                    the class report (report.py)
    OUT/instructor/                    never to be shared: the nbgrader course folder, with
        nbgrader_config.py             so that nbgrader's tools (formgrader, export) work here
        source/<assignment>/           the instructor notebook this class was graded against
        gradebook.db                   every student's scores, the manual grades, the hidden tests
        autograded/<student>/<assignment>/<notebook>.ipynb
        feedback/<student>/<assignment>/<notebook>.html
        pgcourse-state.json            status, reasons, input digest and timing of each student
        logs/                          what nbgrader reported for each student

Workers grade in copies of the release's gradebook; their scores reach this gradebook only
through :meth:`ClassBook.record`, called from the grader's main thread.

Two stores, because each holds what the other cannot: ``gradebook.db`` is nbgrader's own
database (formgrader and ``nbgrader export`` read and write it, and nbgrader's migrations own
its schema, so no table of ours can go in it), and it has no place for what the grader knows
about a submission beyond its scores: its status and reasons, the digest of the staged
notebook (to grade only what changed), the time of each cell and the reference measurement
its limits came from. Those are in ``pgcourse-state.json``, written only by this class.
"""

from __future__ import annotations

import html
import json
import shutil
import warnings
from dataclasses import dataclass
from pathlib import Path

from .course import course_config, feedback_converter, generate, same_tree

STATE_FILE = "pgcourse-state.json"

CONFIG = '''"""nbgrader course directory of one graded class (made by pgcourse grade)."""

from pgcourse.grading.course import configure_course_tools

c = get_config()  # noqa: F821
c.CourseDirectory.root = "."
c.CourseDirectory.source_directory = "source"
c.CourseDirectory.release_directory = "release"
c.CourseDirectory.db_url = "sqlite:///gradebook.db"
configure_course_tools(c)  # the course's feedback pages and grades.csv, as pgcourse makes them
'''


@dataclass(frozen=True)
class Layout:
    """The paths of an output folder (see the module docstring)."""

    out: Path

    @property
    def for_students(self) -> Path:
        return Path(self.out) / "for-students"

    @property
    def instructor(self) -> Path:
        return Path(self.out) / "instructor"

    @property
    def logs(self) -> Path:
        return self.instructor / "logs"

    @property
    def grades(self) -> Path:
        return Path(self.out) / "grades.csv"

    @property
    def report(self) -> Path:
        return Path(self.out) / "report.html"

    def adopt_old_layout(self) -> None:
        """Move an output folder of an earlier version (``course/``, ``feedback/``) into place."""
        for old, new in (("course", self.instructor), ("feedback", self.for_students)):
            if (Path(self.out) / old).is_dir() and not new.exists():
                (Path(self.out) / old).rename(new)


def grade_cells(gradebook, assignment: str) -> list[tuple[str, float, bool]]:
    """[(grade_id, max points, graded by hand?)] of the assignment's notebook, in notebook order."""
    notebook = gradebook.find_assignment(assignment).notebooks[0]
    order = {c.name: i for i, c in enumerate(notebook.source_cells)}
    cells = sorted(notebook.grade_cells, key=lambda c: order.get(c.name, 0))
    return [(c.name, float(c.max_score), c.cell_type == "markdown") for c in cells]


class SourceChanged(Exception):
    """The instructor notebook differs from the one this class was graded against."""


class ClassBook:
    def __init__(self, root: Path, assignment: str):
        self.root = Path(root)
        self.assignment = assignment
        self.db = self.root / "gradebook.db"
        self.state_file = self.root / STATE_FILE
        self.state = json.loads(self.state_file.read_text()) if self.state_file.exists() else {}

    @property
    def students(self) -> dict:
        return self.state.setdefault(self.assignment, {})

    def open(self, solutions: Path, restart: bool = False) -> None:
        """Release the assignment into this course directory the first time.

        Later runs keep it (and the manual grades in it). If ``solutions`` changed since,
        raise SourceChanged unless ``restart``: then the course directory starts over.
        """
        source = self.root / "source" / self.assignment
        if self.db.exists() and source.exists():
            if not same_tree(Path(solutions) / self.assignment, source):
                return
            if not restart:
                raise SourceChanged(
                    f"solutions/{self.assignment} changed since this class was graded into "
                    f"{self.root.parent}; grade again with --redo (this discards the grades, "
                    "manual ones included) or into a new output folder.")
        if self.root.exists():
            shutil.rmtree(self.root)
        self.root.mkdir(parents=True)
        (self.root / "nbgrader_config.py").write_text(CONFIG)
        generate(solutions, self.assignment, self.root, self.db)
        self.state = {}

    def gradebook(self):
        from nbgrader.api import Gradebook

        warnings.filterwarnings("ignore", module="nbgrader")  # SQLAlchemy notices from nbgrader
        return Gradebook(f"sqlite:///{self.db}")

    def notebook_cells(self):
        """(notebook name, [(grade_id, max points, graded by hand?)]) in notebook order."""
        with self.gradebook() as gb:
            return gb.find_assignment(self.assignment).notebooks[0].name, grade_cells(gb, self.assignment)

    @property
    def reference(self) -> dict:
        """What the last reference run measured (timing.Reference.as_dict), or {}."""
        return self.state.get("references", {}).get(self.assignment, {})

    def save_reference(self, reference: dict) -> None:
        self.state.setdefault("references", {})[self.assignment] = reference
        self._save_state()

    def _save_state(self) -> None:
        self.state_file.write_text(json.dumps(self.state, indent=1, sort_keys=True))

    def record(self, student: str, status: str, reasons: list[str], digest: str, result=None,
               worker: str = "", time_limits: str = "") -> None:
        """Write one student's outcome into the class gradebook and the state file.

        ``result`` is the worker.SubmissionResult (scores, graded notebook, feedback page), or
        None for a submission that could not be graded: with no scores it scores 0 everywhere.
        Manual grades survive a regrade of the same notebook and are cleared for a new one.
        ``worker`` is the Dask worker that graded it (cluster.py; empty when graded on this
        machine); ``time_limits`` names the limits it used and the reference measurement they came
        from (grades.csv).
        """
        previous = self.students.get(student, {})
        same_input = previous.get("digest") == digest
        grades, comments = (result.grades, result.comments) if result else ({}, {})
        with self.gradebook() as gb:
            gb.update_or_create_student(student)
            submission = gb.update_or_create_submission(self.assignment, student)
            for notebook in submission.notebooks:
                for grade in notebook.grades:
                    cell = grades.get(grade.name)
                    grade.auto_score = cell["auto_score"] if cell else 0.0
                    grade.needs_manual_grade = cell["needs_manual_grade"] if cell else False
                    if not same_input:
                        grade.manual_score = None
                for comment in notebook.comments:
                    comment.auto_comment = comments.get(comment.name)
            gb.db.commit()
        for folder, text, suffix in (("autograded", result and result.autograded, "ipynb"),
                                     ("feedback", result and result.feedback, "html")):
            target = self.root / folder / student
            if target.exists():
                shutil.rmtree(target)
            if text:
                (target / self.assignment).mkdir(parents=True)
                (target / self.assignment / f"{result.notebook}.{suffix}").write_text(text, encoding="utf-8")
        self.students[student] = {"status": status, "reason": "; ".join(reasons), "digest": digest,
                                  "seconds": round(result.seconds if result else 0.0, 2),
                                  "cells": result.cells if result else {}, "worker": worker,
                                  "time_limits": time_limits}
        self._save_state()

    def feedback(self, out: Path) -> None:
        """One HTML page per student in ``out/<student>.html`` (hidden tests removed).

        Pages the workers made are kept; missing ones (after a manual grade) are made here.
        """
        from nbgrader.coursedir import CourseDirectory

        from .feedback import copy_mathjax

        notebook, _ = self.notebook_cells()
        out.mkdir(parents=True, exist_ok=True)
        copy_mathjax(out)  # the pages load it from here
        missing = [s for s in self.students if not (self.root / "feedback" / s).exists()
                   and (self.root / "autograded" / s / self.assignment).exists()]
        if missing:
            config = course_config(self.root, self.db)
            coursedir = CourseDirectory(config=config)
            coursedir.assignment_id = self.assignment
            converter = feedback_converter(config, coursedir)
            for student in missing:
                coursedir.student_id = student
                converter.start()
        for student, info in self.students.items():
            page = self.root / "feedback" / student / self.assignment / f"{notebook}.html"
            if page.exists():
                shutil.copy(page, out / f"{student}.html")
            else:
                (out / f"{student}.html").write_text(failure_page(student, self.assignment, info["reason"]))

    def export(self, path: Path) -> list[dict]:
        """Write the grade table (grades_csv.py) to ``path`` and return its rows."""
        from .grades_csv import GradesCsv

        with self.gradebook() as gb:
            return GradesCsv(to=str(path), assignment=[self.assignment]).export(gb)


def failure_page(student: str, assignment: str, reason: str) -> str:
    return (f"<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'><title>{html.escape(assignment)}: "
            f"{html.escape(student)}</title></head>\n<body><h1>{html.escape(assignment)}</h1>\n"
            f"<p>Your submission could not be graded automatically, so it scores 0 for now:</p>\n"
            f"<p><strong>{html.escape(reason)}</strong></p>\n"
            "<p>Your instructor has been told and will look at it.</p></body></html>\n")
