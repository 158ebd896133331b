"""``grades.csv``, the grade table: an nbgrader export plugin.

:class:`GradesCsv` is a subclass of nbgrader's own ``CsvExportPlugin``, and the class's course
folder names it in its ``nbgrader_config.py`` (classbook.py), so ``nbgrader export`` run in that
folder writes the same table as ``pgcourse grade`` and ``pgcourse export`` do. One row per
student, columns:

* ``student``, then the points of each graded cell, in notebook order;
* ``total`` and ``max`` (nbgrader's score: a written answer still to grade by hand counts 0);
* ``status`` and ``reason`` (graded, flagged or failed, and why), ``manual_pending`` (the
  written answers still to grade by hand);
* ``worker``: the Dask worker that graded the submission (cluster.py), empty when graded on
  this machine;
* ``time_limits``: which reference measurement of the instructor notebook the student's time
  limits came from (timing.py), empty for a submission that was not run.

The points come from the gradebook; status, reason and time limits from the grader's state
file beside it (classbook.py says why there are two).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

from nbgrader.plugins.export import CsvExportPlugin

from .classbook import STATE_FILE, grade_cells

class GradesCsv(CsvExportPlugin):
    """nbgrader's CSV export with the course's columns (see the module docstring)."""

    def state(self, gradebook) -> dict:
        """The grader's state file, found beside the gradebook's sqlite file."""
        path = Path(gradebook.engine.url.database).with_name(STATE_FILE)
        return json.loads(path.read_text()) if path.exists() else {}

    def rows(self, gradebook) -> tuple[list[str], list[dict]]:
        """(the columns, one row per student) for the assignment (the first of ``assignment``,
        or the gradebook's only one), for the students in ``student`` (default: all graded)."""
        state = self.state(gradebook)
        names = list(self.assignment) or [a.name for a in gradebook.assignments]
        assignment = str(names[0])
        students = state.get(assignment, {})
        chosen = [str(s) for s in self.student] or sorted(students)
        cells = grade_cells(gradebook, assignment)
        rows = []
        for student in chosen:
            info = students.get(student, {})
            submission = gradebook.find_submission(assignment, student)
            scores = {g.name: g for nb in submission.notebooks for g in nb.grades}
            row = {"student": student}
            row.update({name: f"{float(scores[name].score):g}" for name, _, _ in cells})
            row["total"] = f"{sum(float(scores[name].score) for name, _, _ in cells):g}"
            row["max"] = f"{sum(points for _, points, _ in cells):g}"
            row["status"] = info.get("status", "")
            row["reason"] = info.get("reason", "")
            row["manual_pending"] = " ".join(name for name, _, _ in cells if scores[name].needs_manual_grade)
            row["worker"] = info.get("worker", "")
            row["time_limits"] = info.get("time_limits", "")
            rows.append(row)
        fields = ["student", *[name for name, _, _ in cells], "total", "max", "status", "reason",
                  "manual_pending", "worker", "time_limits"]
        return fields, rows

    def export(self, gradebook) -> list[dict]:
        """Write the table to ``to`` (default ``grades.csv``); return its rows."""
        fields, rows = self.rows(gradebook)
        with open(self.to or "grades.csv", "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=fields)
            writer.writeheader()
            writer.writerows(rows)
        return rows
