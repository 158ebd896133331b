"""The students' feedback pages: nbgrader's GenerateFeedback with the course's own template.

The template (templates/pgcourse_feedback) names each test in the table of contents, says
"pending" for written answers still to be graded by hand, wraps long lines and renders math
with MathJax 3 from a ``mathjax/`` folder beside the pages, copied by the helper the book uses
too (pgcourse/mathjax.py): the pages load nothing from another host.
"""

from __future__ import annotations

from pathlib import Path

from nbgrader.preprocessors import GetGrades

from .. import mathjax

TEMPLATES = Path(__file__).with_name("templates")
TEMPLATE = "pgcourse_feedback"

#: The part of the MathJax distribution a feedback page uses: TeX in, CommonHTML out, its
#: fonts, and the TeX extensions ``autoload`` fetches on first use of their macros.
MATHJAX_FILES = ((".", mathjax.ENTRY), ("output/chtml/fonts/woff-v2", "*.woff"), ("input/tex/extensions", "*.js"))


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


def copy_mathjax(folder: Path) -> bool:
    """Put MathJax into ``folder/mathjax`` (once); False if MathJax is not installed."""
    target = Path(folder) / "mathjax"
    return (target / mathjax.ENTRY).exists() or mathjax.copy_mathjax(target, MATHJAX_FILES)
