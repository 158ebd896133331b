"""Sample submissions made from an assignment: answered, partly wrong, empty.

``samples/submissions/`` (graded by ``make grade``) is written by::

    python -m pgcourse.grading.samples

and a test checks that it is up to date with ``solutions/``. The benchmark builds its
synthetic class with the same functions.
"""

from __future__ import annotations

import re
import sys
import tempfile
from pathlib import Path

import nbformat

MARKER = re.compile(r"^\s*### (BEGIN|END) SOLUTION\s*$")

#: The partly wrong sample of 00-intro: reward-to-go that forgets to discount.
WRONG = {
    "00-intro": {
        "returns": '''def discounted_return(rewards, gamma):
    """G^gamma_0 = sum_t gamma^t r_t for the rewards (T,) of one episode."""
    rewards = np.asarray(rewards, dtype=np.float64)
    return float(np.sum(gamma ** np.arange(len(rewards)) * rewards))


def reward_to_go(rewards, gamma):
    """(G^gamma_0, ..., G^gamma_{T-1}) with G^gamma_t = r_t + gamma * G^gamma_{t+1}, G^gamma_T = 0, for one episode."""
    rewards = np.asarray(rewards, dtype=np.float64)
    return np.cumsum(rewards[::-1])[::-1]  # forgot gamma
''',
    },
}


def answer_of(cell) -> str:
    """The instructor's answer with the solution markers removed."""
    return "\n".join(line for line in cell.source.splitlines() if not MARKER.match(line))


def fill(released: Path, source: Path, replace: dict | None = None):
    """The released notebook with each answer cell answered as in the instructor notebook.

    ``replace`` maps grade ids of answer cells to the source to put there instead.
    """
    replace = replace or {}
    answers = {c.metadata["nbgrader"]["grade_id"]: answer_of(c)
               for c in nbformat.read(source, as_version=4).cells
               if c.metadata.get("nbgrader", {}).get("solution")}
    nb = nbformat.read(released, as_version=4)
    for cell in nb.cells:
        meta = cell.metadata.get("nbgrader", {})
        if meta.get("solution"):
            cell.source = replace.get(meta["grade_id"], answers[meta["grade_id"]])
    return nb


def write_samples(name: str, out: Path, solutions: Path = Path("solutions")) -> list[Path]:
    """``out/<student>/<name>/<name>.ipynb`` for the students correct, partly-wrong, empty."""
    from .course import generate

    (source,) = sorted((Path(solutions) / name).glob("*.ipynb"))
    with tempfile.TemporaryDirectory() as tmp:
        released = generate(solutions, name, Path(tmp) / "course", Path(tmp) / "gradebook.db") / source.name
        notebooks = {
            "correct": fill(released, source),
            "partly-wrong": fill(released, source, WRONG.get(name, {})),
            "empty": nbformat.read(released, as_version=4),
        }
    written = []
    for student, nb in notebooks.items():
        path = Path(out) / student / name / source.name
        path.parent.mkdir(parents=True, exist_ok=True)
        nbformat.write(nb, path)
        written.append(path)
    return written


if __name__ == "__main__":
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path("samples/submissions")
    for path in write_samples("00-intro", out):
        print("wrote", path)
