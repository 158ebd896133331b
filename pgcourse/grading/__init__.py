"""The instructor's pipeline around nbgrader: release, check, grade, export.

* :func:`release` — regenerate ``exercises/`` from ``solutions/`` (course.py)
* :func:`check` — run a student's notebook and report its visible tests (check.py)
* :func:`grade` — autograde a class, isolated and in parallel, into grades.csv and feedback
  (grade.py, with collect.py, worker.py, timing.py, sandbox.py, guard.py, tamper.py,
  output.py, classbook.py, grades_csv.py, report.py)
* :func:`export` — rewrite grades.csv and the feedback after manual grading (classbook.py)

Importing this package is cheap; nbgrader is imported when a function needs it.
"""

from pathlib import Path


def release(names=None, solutions="solutions", exercises="exercises"):
    from .course import release as _release

    return _release(names, solutions=solutions, exercises=exercises)


def check(path, timeout=120, progress=None):
    from .check import check as _check

    return _check(path, timeout=timeout, progress=progress)


def grade(submissions, assignment, out, **kwargs):
    from .grade import grade as _grade

    return _grade(submissions, assignment, out, **kwargs)


def export(out, assignment):
    """Rewrite ``out/grades.csv`` and ``out/for-students/`` from the class gradebook.

    Run it after grading written answers by hand in nbgrader's formgrader (in ``out/instructor``).
    """
    import shutil

    from .classbook import ClassBook, Layout
    from .course import fast_gradebooks

    fast_gradebooks()
    layout = Layout(Path(out))
    layout.adopt_old_layout()
    book = ClassBook(layout.instructor, assignment)
    if not book.students:
        raise FileNotFoundError(f"{out}: no graded class for {assignment} here")
    for student in book.students:  # manual grades change the feedback pages
        shutil.rmtree(book.root / "feedback" / student, ignore_errors=True)
    book.feedback(layout.for_students)
    return book.export(layout.grades)
