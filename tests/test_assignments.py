"""Every assignment in solutions/: full marks for the instructor, 0 for a blank release, no leaks.

For each ``solutions/<name>/`` the assignment is released once and graded once per test
run, with two students in one ``pgcourse grade`` run: "instructor" hands in the
instructor notebook, "blank" the released notebook untouched.
"""

import re
import shutil
from pathlib import Path

import nbformat
import pytest

from pgcourse.grading.course import assignment_names, release, same_tree
from pgcourse.grading.grade import grade

ROOT = Path(__file__).resolve().parents[1]
SOLUTIONS = ROOT / "solutions"
EXERCISES = ROOT / "exercises"
NAMES = assignment_names(SOLUTIONS) if SOLUTIONS.exists() else []
# the tests of one assignment share its release and grading: keep them on one xdist worker
PARAMS = [pytest.param(n, marks=pytest.mark.xdist_group(f"assignment-{n}")) for n in NAMES]

_cache = {}


def notebook_of(name):
    (path,) = sorted((SOLUTIONS / name).glob("*.ipynb"))
    return path


def released(name, tmp_path_factory):
    """The assignment released into a temporary exercises folder (once per test run)."""
    key = ("release", name)
    if key not in _cache:
        out = tmp_path_factory.mktemp(f"release-{name}")
        release([name], solutions=SOLUTIONS, exercises=out)
        _cache[key] = out / name
    return _cache[key]


def graded(name, tmp_path_factory):
    """Rows of grades.csv for the students "instructor" and "blank" (once per test run)."""
    key = ("grade", name)
    if key not in _cache:
        base = tmp_path_factory.mktemp(f"grade-{name}")
        nb = notebook_of(name)
        for student, source in [("instructor", nb), ("blank", released(name, tmp_path_factory) / nb.name)]:
            folder = base / "submissions" / student / name
            folder.mkdir(parents=True)
            shutil.copy(source, folder / nb.name)
        rows = grade(base / "submissions", name, base / "out", solutions=SOLUTIONS, jobs=2, echo=lambda s: None)
        _cache[key] = ({r["student"]: r for r in rows}, base / "out")
    return _cache[key]


def autograded_cells(name):
    nb = nbformat.read(notebook_of(name), as_version=4)
    return {c.metadata["nbgrader"]["grade_id"]: float(c.metadata["nbgrader"]["points"])
            for c in nb.cells
            if c.cell_type == "code" and c.metadata.get("nbgrader", {}).get("grade")}


def test_there_are_assignments():
    assert NAMES, "no assignment found in solutions/"


@pytest.mark.parametrize("name", PARAMS)
def test_instructor_notebook_scores_full_marks(name, tmp_path_factory):
    rows, _ = graded(name, tmp_path_factory)
    row = rows["instructor"]
    assert row["status"] == "graded", f"instructor notebook was {row['status']}: {row['reason']}"
    for grade_id, points in autograded_cells(name).items():
        assert float(row[grade_id]) == points, f"{grade_id}: {row[grade_id]} of {points} points"


@pytest.mark.parametrize("name", PARAMS)
def test_blank_release_scores_zero_without_grader_error(name, tmp_path_factory):
    rows, out = graded(name, tmp_path_factory)
    row = rows["blank"]
    assert row["status"] == "graded", f"blank release was {row['status']}: {row['reason']}"
    assert float(row["total"]) == 0, {k: v for k, v in row.items() if k in autograded_cells(name)}
    assert (out / "for-students" / "blank.html").exists()


@pytest.mark.parametrize("name", PARAMS)
def test_exercises_are_a_fresh_release(name, tmp_path_factory):
    differences = same_tree(EXERCISES / name, released(name, tmp_path_factory))
    assert not differences, f"exercises/{name} is out of date ({differences}): run `pgcourse release {name}`"


def hidden_lines(name):
    """Significant lines of solutions and hidden tests that appear nowhere else in the source."""
    nb = nbformat.read(notebook_of(name), as_version=4)
    secret, public = set(), set()
    for cell in nb.cells:
        meta = cell.metadata.get("nbgrader", {})
        if cell.cell_type == "markdown" and meta.get("solution"):
            secret.update(cell.source.splitlines())  # model answer of a written question
            continue
        inside = False
        for line in cell.source.splitlines():
            if re.search(r"### (BEGIN|END) (SOLUTION|HIDDEN TESTS)", line):
                inside = "BEGIN" in line
                continue
            (secret if inside else public).add(line)
    return {s.strip() for s in secret - public if len(s.strip()) >= 12 and s.strip() not in
            {l.strip() for l in public}}


@pytest.mark.parametrize("name", PARAMS)
def test_no_solution_or_hidden_test_in_exercises(name):
    text = "\n".join(p.read_text(errors="replace") for p in (EXERCISES / name).rglob("*") if p.is_file())
    released_lines = set()
    for p in (EXERCISES / name).glob("*.ipynb"):
        for cell in nbformat.read(p, as_version=4).cells:
            released_lines.update(l.strip() for l in cell.source.splitlines())
    leaked = sorted(line for line in hidden_lines(name) if line in released_lines)
    assert not leaked, f"exercises/{name} contains solution or hidden-test lines: {leaked[:5]}"
    assert "BEGIN HIDDEN TESTS" not in text and "BEGIN SOLUTION" not in text
