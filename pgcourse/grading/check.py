"""``pgcourse check NOTEBOOK``: run a student's notebook and say which visible tests pass.

The student's own machine, the student's own notebook: nothing here is hidden or sandboxed.
Every cell runs in order in a fresh kernel, as nbgrader's autograder runs it (its own
``Execute`` preprocessor: an error does not stop the run), and each autograded test cell is
scored by nbgrader's own ``determine_grade``, so the points are the grader's (for the visible
tests)::

    PASS     test_rtg   2 / 2
    FAIL     test_gae   0 / 3     AssertionError: advantages is wrong in 4 of 12 entries ...
    ERROR    test_loss  0 / 1     NameError: name 'policy_loss' is not defined
    TIMEOUT  test_learns 0 / 3    TimeoutError: This cell took longer than the 120 s limit ...

FAIL is a test that ran and found a wrong answer (an ``AssertionError``) or a test cell that
wrote to stderr (a warning: nbgrader gives such a cell 0); ERROR is any other exception, which
usually means that an answer cell above is unfinished or broken. Under each line come the last
lines the test printed (the return a training test reached, say).
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path


ANSI = re.compile(r"\x1b\[[0-9;]*[A-Za-z]")


class NotebookError(Exception):
    """The file cannot be checked (missing, not a notebook); the message says why."""


@dataclass
class TestResult:
    grade_id: str
    points: float  # the most the cell can score
    status: str  # PASS, PART (partial credit), FAIL, TIMEOUT or ERROR
    message: str = ""
    score: float = 0.0  # what nbgrader gives it
    printed: list = field(default_factory=list)  # what the cell printed (stdout lines)


def read_notebook(path: Path):
    """Read ``path`` as a notebook (upgraded to nbformat 4) or raise NotebookError saying why."""
    import nbformat

    path = Path(path)
    if not path.exists():
        raise NotebookError(f"{path}: no such file.")
    if path.is_dir():
        raise NotebookError(f"{path} is a folder; give the path of the .ipynb file.")
    try:
        with open(path, encoding="utf-8") as f:
            json.load(f)
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise NotebookError(f"{path} is not a notebook: it is not valid JSON ({e}).") from None
    try:
        return nbformat.read(path, as_version=4)
    except Exception as e:  # nbformat raises several types for malformed notebooks
        raise NotebookError(f"{path} is not a notebook nbformat can read ({e}).") from None


def first_error_line(outputs) -> tuple[str, str] | None:
    """(exception name, "Name: message" first line) of the first error output, or None."""
    for output in outputs:
        if output.get("output_type") == "error":
            value = ANSI.sub("", str(output.get("evalue", ""))).strip().splitlines()
            line = output["ename"] + (": " + value[0] if value else "")
            return output["ename"], line
    return None


def graded_cells(nb):
    """The autograded test cells of ``nb``: code cells with nbgrader ``grade: true``."""
    for cell in nb.cells:
        meta = cell.get("metadata", {}).get("nbgrader", {})
        if cell.cell_type == "code" and meta.get("grade") and not meta.get("solution"):
            yield cell, meta


def check(path, timeout: int = 120, progress: bool | None = None) -> list[TestResult]:
    """Execute the notebook at ``path`` and return one TestResult per autograded test cell.

    It runs as nbgrader's autograder runs a notebook (its ``Execute`` preprocessor, errors do
    not stop the run) and scores each test cell with nbgrader's own ``determine_grade``: an
    error or anything written to stderr scores 0, a number as the cell's last value is partial
    credit. ``timeout`` is the limit in seconds for each cell. ``progress`` shows a progress
    bar on stderr (default: in a terminal). The notebook file is not modified.
    """
    from nbclient.exceptions import CellTimeoutError, DeadKernelError
    from nbgrader.preprocessors import Execute
    from nbgrader.utils import determine_grade

    from ..progress import progress as progress_bar
    from .output import Explain

    path = Path(path)
    nb = read_notebook(path)
    tests = list(graded_cells(nb))
    if not tests:
        raise NotebookError(f"{path} has no autograded test cells (is it an exercise notebook?).")
    bar = progress_bar(total=len(nb.cells), desc="running", enabled=progress, unit="cell")

    def started(cell, cell_index):
        bar.set_description(cell.get("metadata", {}).get("nbgrader", {}).get("grade_id") or f"cell {cell_index + 1}")
        bar.update(1)

    executor = Execute(timeout=timeout, kernel_name="python3",
                       extra_arguments=["--IPKernelApp.log_level=ERROR"],  # no notices about the transport
                       on_cell_start=started)
    died = None
    try:
        executor.preprocess(nb, {"metadata": {"path": str(path.parent.resolve())}})
    except DeadKernelError:
        died = "the kernel died (os._exit, a crash, or memory exhausted); the grader scores such a notebook 0"
    except CellTimeoutError:
        died = "the kernel stopped responding after a cell was interrupted at its time limit"
    finally:
        bar.close()
    nb, _ = Explain(default_limit=float(timeout)).preprocess(nb, {})
    results = []
    for cell, meta in graded_cells(nb):
        points = float(meta.get("points", 0))
        facts = cell.get("metadata", {}).get("pgcourse", {})
        message = facts.get("error", "")
        score = 0.0 if died else determine_grade(cell)[0]
        if died:
            status, message = "ERROR", died
        elif score >= points:
            status, message = "PASS", ""
        elif facts.get("timed_out"):
            status = "TIMEOUT"
        elif message.startswith("AssertionError"):
            status = "FAIL"
        elif message.startswith("wrote to stderr"):
            status = "FAIL"
        elif 0 < score < points:
            status, message = "PART", f"partial credit: the cell's last value says {score:g} of {points:g}"
        else:
            status = "ERROR"
        printed = [line for o in cell.get("outputs", []) if o.get("output_type") == "stream" and o.get("name") == "stdout"
                   for line in o.get("text", "").splitlines() if line.strip()]
        results.append(TestResult(meta.get("grade_id", "?"), points, status, message, float(score), printed))
    return results


def format_results(results: list[TestResult], printed_lines: int = 4) -> str:
    """One line per test cell with its points (and the last lines the cell printed), and a
    closing line with the total."""
    width = max(len(r.grade_id) for r in results)
    lines = []
    for r in results:
        points = f"{r.score:g} / {r.points:g}"
        lines.append(f"{r.status:<7}  {r.grade_id:<{width}}  {points:<9} {r.message}".rstrip())
        for line in r.printed[-printed_lines:]:
            lines.append(f"{'':<7}  {'':<{width}}  | {line[:200]}")
    scored = sum(r.score for r in results)
    total = sum(r.points for r in results)
    n_pass = sum(r.status == "PASS" for r in results)
    lines.append(f"{n_pass} of {len(results)} test cells pass: {scored:g} of {total:g} points from the visible tests. "
                 "The grader runs hidden tests too, and written answers are graded by hand.")
    return "\n".join(lines)
