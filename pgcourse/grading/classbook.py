"""The class's nbgrader course directory in ``OUT/course``: one gradebook, written from one place.

::

    OUT/course/nbgrader_config.py      so that nbgrader's tools (formgrader, export) work here
    OUT/course/source/<assignment>/    the instructor notebook this class was graded against
    OUT/course/gradebook.db            every student's scores, and the manual grades
    OUT/course/autograded/<student>/<assignment>/<notebook>.ipynb
    OUT/course/feedback/<student>/<assignment>/<notebook>.html
    OUT/course/pgcourse-state.json     status, reasons and input digest of each student

Workers grade in copies of the release's gradebook; their scores reach this gradebook only
through :meth:`ClassBook.record`, called from the grader's main thread.
"""

from __future__ import annotations

import csv
import html
import json
import shutil
import warnings
from pathlib import Path

from .course import course_config, feedback_converter, generate, same_tree

CONFIG = '''"""nbgrader course directory of one graded class (made by pgcourse grade)."""

c = get_config()  # noqa: F821
c.CourseDirectory.root = "."
c.CourseDirectory.source_directory = "source"
c.CourseDirectory.release_directory = "release"
c.CourseDirectory.db_url = "sqlite:///gradebook.db"
# feedback never shows the hidden tests (nbgrader leaks them by default); the course's page
# template (pgcourse/grading/feedback.py)
c.GenerateFeedback.preprocessors = [
    "pgcourse.grading.feedback.GetGradesAndPending",
    "nbgrader.preprocessors.ClearHiddenTests",
    "nbconvert.preprocessors.CSSHTMLHeaderPreprocessor",
]
import os, nbgrader, pgcourse.grading.feedback as _feedback  # noqa: E401,E402
c.HTMLExporter.template_name = _feedback.TEMPLATE
c.HTMLExporter.extra_template_basedirs = [
    str(_feedback.TEMPLATES),
    os.path.join(os.path.dirname(nbgrader.__file__), "server_extensions", "formgrader", "templates"),
]
'''


class SourceChanged(Exception):
    """The instructor notebook differs from the one this class was graded against."""


class ClassBook:
    def __init__(self, root: Path, assignment: str):
        self.root = Path(root)
        self.assignment = assignment
        self.db = self.root / "gradebook.db"
        self.state_file = self.root / "pgcourse-state.json"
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
            assignment = gb.find_assignment(self.assignment)
            notebook = assignment.notebooks[0]
            order = {c.name: i for i, c in enumerate(notebook.source_cells)}
            cells = sorted(notebook.grade_cells, key=lambda c: order.get(c.name, 0))
            return notebook.name, [(c.name, float(c.max_score), c.cell_type == "markdown") for c in cells]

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
        ``worker`` and ``time_limits`` say which Dask worker graded it with which limits
        (cluster.py; empty when graded on this machine).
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
        """Write the grade table (one row per student) to ``path`` and return its rows.

        Columns: student, one per graded cell (points), total, max, status, reason,
        manual_pending (written answers still to be graded by hand), worker and time_limits
        (the Dask worker that graded it and the limits it measured; empty when graded here).
        """
        _, cells = self.notebook_cells()
        rows = []
        with self.gradebook() as gb:
            for student in sorted(self.students):
                info = self.students[student]
                row = {"student": student}
                pending = []
                submission = gb.find_submission(self.assignment, student)
                scores = {g.name: g for nb in submission.notebooks for g in nb.grades}
                for name, _, _ in cells:
                    grade = scores[name]
                    row[name] = f"{float(grade.score):g}"
                    if grade.needs_manual_grade:
                        pending.append(name)
                row["total"] = f"{sum(float(scores[n].score) for n, _, _ in cells):g}"
                row["max"] = f"{sum(m for _, m, _ in cells):g}"
                row["status"] = info["status"]
                row["reason"] = info["reason"]
                row["manual_pending"] = " ".join(pending)
                row["worker"] = info.get("worker", "")
                row["time_limits"] = info.get("time_limits", "")
                rows.append(row)
        fields = ["student", *[n for n, _, _ in cells], "total", "max", "status", "reason", "manual_pending", "worker",
                  "time_limits"]
        with open(path, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=fields)
            writer.writeheader()
            writer.writerows(rows)
        return rows


def failure_page(student: str, assignment: str, reason: str) -> str:
    return (f"<!DOCTYPE html>\n<html><head><meta charset='utf-8'><title>{html.escape(assignment)}: "
            f"{html.escape(student)}</title></head>\n<body><h1>{html.escape(assignment)}</h1>\n"
            f"<p>Your submission could not be graded automatically, so it scores 0 for now:</p>\n"
            f"<p><strong>{html.escape(reason)}</strong></p>\n"
            "<p>Your instructor has been told and will look at it.</p></body></html>\n")
