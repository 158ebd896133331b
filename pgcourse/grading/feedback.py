"""The students' feedback pages: nbgrader's GenerateFeedback with the course's own template.

The template (templates/pgcourse_feedback) names each test in the table of contents, says
"pending" for written answers still to be graded by hand, wraps long lines and renders math
with MathJax 3 from ``feedback/mathjax/`` beside the pages, copied from the
``django-static-mathjax`` package as the book does (book/_ext/local_mathjax.py): the pages
load nothing from another host.
"""

from __future__ import annotations

import shutil
from importlib import resources
from pathlib import Path

from nbgrader.preprocessors import GetGrades

TEMPLATES = Path(__file__).with_name("templates")
TEMPLATE = "pgcourse_feedback"

#: The part of the MathJax distribution a feedback page uses: TeX in, CommonHTML out, its
#: fonts, and the TeX extensions ``autoload`` fetches on first use of their macros.
MATHJAX_FILES = ((".", "tex-chtml.js"), ("output/chtml/fonts/woff-v2", "*.woff"), ("input/tex/extensions", "*.js"))


class GetGradesAndPending(GetGrades):
    """nbgrader's GetGrades, and which answers still wait for a human (``nbgrader.pending``)."""

    def preprocess(self, nb, resources):
        nb, resources = super().preprocess(nb, resources)
        resources["nbgrader"]["pending_points"] = sum(
            float(c.metadata.nbgrader["points"]) for c in nb.cells
            if c.metadata.get("nbgrader", {}).get("pending"))
        return nb, resources

    def _get_score(self, cell, resources):
        super()._get_score(cell, resources)
        grade = self.gradebook.find_grade(cell.metadata["nbgrader"]["grade_id"], self.notebook_id,
                                          self.assignment_id, self.student_id)
        cell.metadata.nbgrader["pending"] = bool(grade.needs_manual_grade)


def mathjax_root() -> Path | None:
    """The ``es5/`` folder of the installed MathJax copy, or None if it is not installed."""
    try:
        root = Path(str(resources.files("mathjax"))) / "static" / "mathjax" / "es5"
    except ModuleNotFoundError:
        return None
    return root if (root / "tex-chtml.js").is_file() else None


def copy_mathjax(folder: Path) -> bool:
    """Put MathJax into ``folder/mathjax`` (once); False if MathJax is not installed."""
    root = mathjax_root()
    if root is None:
        return False
    target = Path(folder) / "mathjax"
    if (target / "tex-chtml.js").exists():
        return True
    for sub, pattern in MATHJAX_FILES:
        for path in sorted((root / sub).glob(pattern)):
            if path.name == "all-packages.js":  # the bundle of every extension, for -full builds only
                continue
            destination = target / path.relative_to(root)
            destination.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(path, destination)
    return True
