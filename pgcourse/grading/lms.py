"""Grades in the file a learning-management system imports as it is: Canvas, Moodle or plain CSV.

The grader names students by their submission folders; the LMS by its own ids. A roster (CSV,
one row per enrolled student) maps one to the other. Its columns:

    student        the submission folder's name (required)
    name           the student's name as the LMS shows it ("Doe, Jane")
    lms_id         Canvas's user ID (the "ID" column of a Canvas gradebook export)
    sis_user_id    Canvas's SIS User ID        sis_login_id   Canvas's SIS Login ID
    section        Canvas's section
    id_number      Moodle's "ID number" (profile field idnumber)
    email          Moodle's "Email address"

Formats (each is the layout of that LMS's own gradebook export, which its import reads back):

* ``canvas``: the header ``Student, ID, SIS User ID, SIS Login ID, Section, <assignment>``, then
  the ``Points Possible`` row (the assignment's maximum), then one row per student. Canvas
  matches a student by ID, SIS User ID or SIS Login ID; the assignment column by the id in
  parentheses in its title (``--column "00-intro (12345)"``, from a Canvas export), or, with a
  new title, creates the assignment.
* ``moodle``: the header ``ID number, Email address, <assignment>``, one row per student. At
  import (Grades > Import > CSV file) map "ID number" to ``useridnumber`` (or "Email address"
  to ``useremail``) and the assignment column to its grade item.
* ``csv``: ``student, lms_id, score, total, penalty, max, status``: for anything else.

The score sent is grades.csv's ``score`` (the total minus the late penalty, late.py), or its
``total`` when no penalty was applied. A roster student without a submission gets an explicit
0 (``missing="zero"``, the default) or an empty cell (``missing="empty"``: the LMS then shows
no grade). Submissions that are in no roster row are returned (and printed by ``pgcourse
export``), never dropped silently; nor is a roster row without the ids its format needs.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path

FORMATS = ("canvas", "moodle", "csv")
ROSTER_COLUMNS = ("student", "name", "lms_id", "sis_user_id", "sis_login_id", "section", "id_number", "email")
CANVAS_HEADER = ["Student", "ID", "SIS User ID", "SIS Login ID", "Section"]
POINTS_POSSIBLE = "    Points Possible"  # the second row of a Canvas export, as Canvas writes it
MOODLE_HEADER = ["ID number", "Email address"]
NEEDS = {"canvas": ("lms_id", "sis_user_id", "sis_login_id"), "moodle": ("id_number", "email"), "csv": ()}


@dataclass
class Exported:
    path: Path
    students: int = 0  # rows written
    missing: list[str] = field(default_factory=list)  # in the roster, no submission
    not_in_roster: list[str] = field(default_factory=list)  # graded, but in no roster row
    failed: list[str] = field(default_factory=list)  # graded as failed: 0 until looked at


def read_roster(path: Path) -> list[dict]:
    """The roster's rows (missing optional columns read as empty); a repeated student is an error."""
    with open(path, newline="", encoding="utf-8-sig") as f:
        reader = csv.DictReader(f)
        if "student" not in (reader.fieldnames or []):
            raise ValueError(f"{path}: the roster needs a 'student' column (the submission folder's name); "
                             f"its columns: {', '.join(reader.fieldnames or [])}")
        rows = [{c: (row.get(c) or "").strip() for c in ROSTER_COLUMNS} for row in reader]
    seen = set()
    for row in rows:
        if row["student"] in seen:
            raise ValueError(f"{path}: student {row['student']!r} is in the roster twice")
        seen.add(row["student"])
    return rows


def read_grades(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def export(grades: list[dict], roster: list[dict], fmt: str, path: Path, column: str,
           missing: str = "zero") -> Exported:
    """Write the grades of the roster's students to ``path`` in format ``fmt``; say what did not match."""
    if fmt not in FORMATS:
        raise ValueError(f"format {fmt!r}: one of {', '.join(FORMATS)}")
    if missing not in ("zero", "empty"):
        raise ValueError(f"missing={missing!r}: zero or empty")
    lacking = [r["student"] for r in roster if NEEDS[fmt] and not any(r[c] for c in NEEDS[fmt])]
    if lacking:
        raise ValueError(f"{fmt} needs one of {', '.join(NEEDS[fmt])} for every student; the roster has none "
                         f"for: {', '.join(lacking)}")
    by_student = {g["student"]: g for g in grades}
    maximum = grades[0]["max"] if grades else ""
    result = Exported(Path(path))
    result.not_in_roster = sorted(set(by_student) - {r["student"] for r in roster})
    lines = []
    for person in roster:
        graded = by_student.get(person["student"])
        if graded is None:
            result.missing.append(person["student"])
            score, total, penalty, status = ("0" if missing == "zero" else ""), "", "", "missing"
        else:
            score = graded.get("score") or graded["total"]
            total, penalty, status = graded["total"], graded.get("penalty") or "0", graded["status"]
            if status == "failed":
                result.failed.append(person["student"])
        if fmt == "canvas":
            lines.append([person["name"] or person["student"], person["lms_id"], person["sis_user_id"],
                          person["sis_login_id"], person["section"], score])
        elif fmt == "moodle":
            lines.append([person["id_number"], person["email"], score])
        else:
            lines.append([person["student"], person["lms_id"], score, total, penalty, maximum, status])
    with open(path, "w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        if fmt == "canvas":
            writer.writerow([*CANVAS_HEADER, column])
            writer.writerow([POINTS_POSSIBLE, "", "", "", "", maximum])
        elif fmt == "moodle":
            writer.writerow([*MOODLE_HEADER, column])
        else:
            writer.writerow(["student", "lms_id", "score", "total", "penalty", "max", "status"])
        writer.writerows(lines)
    result.students = len(lines)
    return result


def export_class(out: Path, assignment: str, rows: list[dict], fmt: str | None = None, roster: Path | None = None,
                 column: str | None = None, missing: str = "zero", output: Path | None = None,
                 submissions: Path | None = None, due: str | None = None, late_penalty: str = "none"):
    """After ``pgcourse export`` rewrote grades.csv (``rows``): the late columns, then the LMS file.

    Returns the Exported summary, or None without ``fmt``.
    """
    from . import late

    out = Path(out)
    if due is not None or submissions is not None:
        if due is None or submissions is None:
            raise ValueError("late penalties need both the submissions folder (its timestamp.txt files) and the due date")
        maximum = float(rows[0]["max"]) if rows else 0.0
        times = late.timestamps(Path(submissions), assignment)
        late.apply(rows, times, late.parse_time(due), late.Penalty(late_penalty, maximum))
        late.write(out / "grades.csv", rows)
    if fmt is None:
        return None
    if roster is None:
        raise ValueError(f"--format {fmt} needs --roster (a CSV mapping submission folders to LMS ids)")
    output = Path(output) if output else out / f"{assignment}-{fmt}.csv"
    return export(rows, read_roster(Path(roster)), fmt, output, column or assignment, missing)
