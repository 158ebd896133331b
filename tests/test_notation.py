"""One symbol, one meaning: spellings that would give a symbol of intro.md's notation table a second
meaning are forbidden in the book, in the assignments and in the docstrings that follow the book's
notation.

Each rule names the symbol, a regular expression for the forbidden spelling, where it applies and
what to write instead.  The rules apply to every line of the chapters and of intro.md, and to what
a student reads in an assignment: its markdown cells and the strings of its test cells (the
messages of the asserts and checks, visible and hidden), read from the instructor notebooks in
solutions/, which hold everything the released ones do.  The rules are spellings of the book's
LaTeX; a message written in plain words ("epsilon", not "\\epsilon") passes them unless it pastes
such a spelling.  A new clash of a listed kind fails here with the file and line, or the notebook,
the cell and the line in it.
"""

import ast
import functools
import inspect
import pathlib
import re

import nbformat
import pytest

from pgcourse import returns, shaping

ROOT = pathlib.Path(__file__).resolve().parents[1]
BOOK = sorted((ROOT / "book").glob("[0-9][0-9]-*.md")) + [ROOT / "intro.md"]
NOTEBOOKS = sorted((ROOT / "solutions").glob("[0-9][0-9]-*/*.ipynb"))

# (symbol, forbidden regex, where it applies (None: everywhere; else the names of chapters and
# assignments without extension, "08-trust-regions" for Chapter 8 and its assignment), what to write
# instead)
RULES = [
    ("epsilon", r"\\varepsilon", None,
     r"write \epsilon for the clip radius and the finite-difference step; standard-normal noise is z"),
    ("epsilon", r"\\epsilon\s*=\s*\\max", None, r"max |A| is A_{\max}, not \epsilon"),
    ("lambda", r"\\lambda\s*F\b", None, r"lambda is GAE's alone; TRPO's Lagrange multiplier is \nu"),
    ("alpha", r"\\alpha_s\b|\\alpha\s*=\s*\\max_s", None, "alpha is a step size; the TV distance is D_s, D"),
    ("w", r"Q_w\b|\\nabla_w\b|\bw\^\\top", None,
     r"w is the importance ratio; the compatible critic's weights are \phi"),
    ("zeta", r"\\mathbb E_\{s_0, z, w\}|\bw_\{0:T", None, r"the dynamics noise is \zeta, not w"),
    ("w", r"\bw_[nm]\b", None,
     r"w is the importance ratio; the weights of the n-step estimators in GAE's average are p_n"),
    ("G_t", r"(?<![\^])\bG_t\s*=\s*\\sum[^$]*\\gamma", None, r"G_t is undiscounted; the discounted one is G^\gamma_t"),
    ("Z", r"\bZ\s*=\s*\\sum_s", None, r"Z is CEM's extra noise; a total mass is \lVert\rho_\pi\rVert_1"),
    ("eta", r"\\eta(?![_a-zA-Z])", ["08-trust-regions"],
     r"Chapter 8's return is discounted: \eta_\gamma (undiscounted \eta is Chapter 0's)"),
    ("J", r"\\nabla_\\theta J\(\\theta\) = \\nabla_\\theta\\, \\mathbb E[^$]*\\gamma\^t", None,
     r"an objective with gamma^t is J_\gamma"),
    ("J", r"\\nabla_\\theta J(\(\\theta\))?\s*=\s*(\\sum_s|\\int)\s*\\rho", None,
     r"a gradient that weights states by the discounted visitation rho is that of J_\gamma"),
]


def book_lines(files):
    for path in BOOK:
        if files is None or path.stem in files:
            for number, line in enumerate(path.read_text().splitlines(), 1):
                yield f"{path.relative_to(ROOT)}:{number}", line


def strings_of(code):
    """(line, text) of every string in a cell's code; an f-string's fields read as "{}"."""
    tree = ast.parse(code)
    in_fstring = {id(part) for node in ast.walk(tree) if isinstance(node, ast.JoinedStr)
                  for part in ast.walk(node) if part is not node}
    for node in ast.walk(tree):
        if id(node) in in_fstring:  # a piece of an f-string, or its format spec
            continue
        if isinstance(node, ast.JoinedStr):
            yield node.lineno, "".join(part.value if isinstance(part, ast.Constant) else "{}"
                                       for part in node.values)
        elif isinstance(node, ast.Constant) and isinstance(node.value, str):
            yield node.lineno, node.value


@functools.cache
def lines_of_notebook(path):
    """(where, line) of what a student reads: the markdown cells and the strings of the test cells."""
    rows = []
    for number, cell in enumerate(nbformat.read(path, as_version=4).cells, 1):
        name = cell.metadata.get("nbgrader", {}).get("grade_id", f"#{number}")
        where = f"{path.relative_to(ROOT)}: cell {name}"
        if cell.cell_type == "markdown":
            rows += [(f"{where}, markdown line {k}", line) for k, line in enumerate(cell.source.splitlines(), 1)]
        elif cell.cell_type == "code" and cell.metadata.get("nbgrader", {}).get("grade"):
            rows += [(f"{where}, message on line {k}", line)
                     for k, text in strings_of(cell.source) for line in text.splitlines()]
    return tuple(rows)


def notebook_lines(files):
    for path in NOTEBOOKS:
        if files is None or path.stem in files:
            yield from lines_of_notebook(path)


RULE_IDS = [f"{r[0]}:{r[1][:20]}" for r in RULES]


@pytest.mark.parametrize("symbol, pattern, files, instead", RULES, ids=RULE_IDS)
def test_no_second_meaning_in_the_book(symbol, pattern, files, instead):
    regex = re.compile(pattern)
    hits = [f"{where}: {line.strip()[:100]}" for where, line in book_lines(files) if regex.search(line)]
    assert not hits, f"{symbol}: {instead}\n" + "\n".join(hits)


@pytest.mark.parametrize("symbol, pattern, files, instead", RULES, ids=RULE_IDS)
def test_no_second_meaning_in_the_assignments(symbol, pattern, files, instead):
    regex = re.compile(pattern)
    hits = [f"{where}: {line.strip()[:100]}" for where, line in notebook_lines(files) if regex.search(line)]
    assert not hits, f"{symbol}: {instead}\n" + "\n".join(hits)


def test_every_assignment_is_read():
    """Each instructor notebook gives markdown and test messages to the rules, a hidden test's too."""
    assert NOTEBOOKS
    for path in NOTEBOOKS:
        wheres = [where for where, _ in lines_of_notebook(path)]
        assert any("markdown line" in where for where in wheres), f"{path.name}: no markdown read"
        assert any("message" in where for where in wheres), f"{path.name}: no test message read"
    hidden = "the returned gradient is still attached to a computation graph"  # a hidden test of assignment 2
    assert any(hidden in line for _, line in notebook_lines(["02-score-function"]))


def test_strings_of_a_test_cell():
    code = 'x = 1\nassert x, f"x is {x:.2f}, not \\\\epsilon"\ncheck(x, "the value of x")\n'
    assert sorted(text for _, text in strings_of(code)) == ["the value of x", "x is {}, not \\epsilon"]


def test_rules_apply_to_files_that_exist():
    names = {path.stem for path in BOOK + NOTEBOOKS}
    for symbol, _, files, _ in RULES:
        assert files is None or set(files) <= names, symbol


@pytest.mark.parametrize("module", [returns, shaping])
def test_docstrings_write_the_discounted_reward_to_go_with_gamma(module):
    """G_t is undiscounted in the book; a docstring that defines G_t with a discount misnames it."""
    regex = re.compile(r"(?<![\^])\bG_t\s*(=|<-)[^\n]*gamma")
    texts = [inspect.getdoc(module)] + [inspect.getdoc(f) for _, f in inspect.getmembers(module, inspect.isfunction)
                                        if f.__module__ == module.__name__]
    hits = [line for text in texts if text for line in text.splitlines() if regex.search(line)]
    assert not hits, "\n".join(hits)


def test_no_potential_is_called_phi():
    """phi is a critic's parameters only: the shaping potential is Phi, `potential` in the code."""
    for name, function in inspect.getmembers(shaping, inspect.isfunction):
        if function.__module__ == shaping.__name__:
            assert "phi" not in inspect.signature(function).parameters, name
    assert "phi" not in inspect.signature(shaping.PotentialShaping).parameters
