"""Every number a chapter prints is fixed by the chapter itself, not by the state of the global
random generators when its kernel starts.

A chapter that draws from torch's or numpy's global generator without seeding it first prints
numbers that change from build to build, and an assertion about them may hold on some builds
only (a random MDP drawn that way once failed the book build about one time in seven). So each
chapter is executed twice, with the global generators of ``random``, ``numpy`` and ``torch``
seeded differently in a hidden first cell, and the text it prints must be the same both times.

Only what cannot depend on randomness is left out of the comparison: lines that report time
(``executed in 12 s``, a ``wall_time`` column) and object addresses (``0x7f...``). A chapter whose
output differs fails with the first cell that differs, so the draw to seed is easy to find.

Set ``PGCOURSE_SEED_CHAPTERS`` to a comma-separated list of chapter stems (``08-trust-regions``) to
check only those.
"""

import collections
import os
import pathlib
import re

import jupytext
import nbformat
import pytest
from nbclient import NotebookClient

from test_book import chapter_files

ROOT = pathlib.Path(__file__).resolve().parents[1]
SEEDS = (1, 2)

_only = os.environ.get("PGCOURSE_SEED_CHAPTERS")
CHAPTERS = [c for c in chapter_files() if not _only or pathlib.Path(c).name in _only.split(",")]

# Output that legitimately changes between two executions with the same random numbers.
VOLATILE = [
    re.compile(r"0x[0-9a-f]{6,}"),                                    # object addresses
    re.compile(r"\d[\d,.]*\s*(s|ms|seconds|min)\b"),                  # durations
]
TIME_WORDS = re.compile(r"wall[_ ]time|seconds|executed in|took|load average", re.IGNORECASE)


def seed_cell(seed):
    return nbformat.v4.new_code_cell(
        "import random, numpy, torch\n"
        f"random.seed({seed}); numpy.random.seed({seed}); torch.manual_seed({seed})"
    )


def normalise(text):
    """Text of one output with the volatile parts masked; a line about time is dropped."""
    lines = []
    for line in text.splitlines():
        if TIME_WORDS.search(line):
            continue
        for pattern in VOLATILE:
            line = pattern.sub("<volatile>", line)
        lines.append(line.rstrip())
    return "\n".join(lines)


def printed_text(notebook):
    """What each code cell printed or displayed as text, keyed by (cell number, kind)."""
    out = collections.defaultdict(str)
    for number, cell in enumerate(notebook.cells[1:]):  # the first cell is the hidden seed cell
        if cell.cell_type != "code":
            continue
        for output in cell.get("outputs", []):
            if output.output_type == "stream":
                out[(number, output.name)] += output.text
            elif output.output_type in ("execute_result", "display_data"):
                plain = output.get("data", {}).get("text/plain")
                if plain and not plain.startswith("<Figure size"):
                    out[(number, "text")] += plain + "\n"
            elif output.output_type == "error":
                out[(number, "error")] += f"{output.ename}: {output.evalue}\n"
    return {key: normalise(text) for key, text in out.items()}


def execute_with_global_seed(chapter, seed):
    notebook = jupytext.read(ROOT / f"{chapter}.md")
    notebook.cells.insert(0, seed_cell(seed))
    client = NotebookClient(notebook, timeout=1200, kernel_name="python3", allow_errors=True,
                            resources={"metadata": {"path": str((ROOT / chapter).parent)}})
    client.execute(env={**os.environ, "PGCOURSE_QUIET": "1"})
    return printed_text(notebook)


def first_difference(a, b):
    for key in sorted(set(a) | set(b)):
        if a.get(key) != b.get(key):
            return key, a.get(key, "<nothing>"), b.get(key, "<nothing>")
    return None


def test_normalise_keeps_numbers_that_are_not_times():
    assert normalise("C = 95.3; mean 0.001 at 0x7f3a2b1c4d50") == "C = 95.3; mean 0.001 at <volatile>"
    assert normalise("first line\nchapter executed in 31 s\nlast") == "first line\nlast"


@pytest.mark.book
@pytest.mark.parametrize("chapter", CHAPTERS, ids=lambda c: pathlib.Path(c).name)
def test_chapter_prints_the_same_whatever_the_global_seed(chapter):
    runs = [execute_with_global_seed(chapter, seed) for seed in SEEDS]
    errors = {key: text for key, text in runs[0].items() if key[1] == "error"}
    assert not errors, f"{chapter} raised: {errors}"
    difference = first_difference(*runs)
    assert difference is None, (
        f"{chapter}: code cell {difference[0][0] + 1} prints different {difference[0][1]} when the global "
        f"generators are seeded {SEEDS[0]} and {SEEDS[1]} at kernel start; some draw in it (or before it) "
        f"comes from the global generator: seed it from an explicit generator.\n"
        f"with seed {SEEDS[0]}:\n{difference[1][:1500]}\nwith seed {SEEDS[1]}:\n{difference[2][:1500]}"
    )
