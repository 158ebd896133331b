"""One symbol, one meaning: spellings that would give a symbol of intro.md's notation table a second
meaning are forbidden in the book and in the docstrings that follow the book's notation.

Each rule names the symbol, a regular expression for the forbidden spelling, where it applies and
what to write instead.  A new clash of a listed kind fails here with the file and line.
"""

import inspect
import pathlib
import re

import pytest

from pgcourse import returns, shaping

ROOT = pathlib.Path(__file__).resolve().parents[1]
BOOK = sorted((ROOT / "book").glob("[0-9][0-9]-*.md")) + [ROOT / "intro.md"]

# (symbol, forbidden regex, files it applies to (None: every book file), what to write instead)
RULES = [
    ("epsilon", r"\\varepsilon", None,
     r"write \epsilon for the clip radius and the finite-difference step; standard-normal noise is z"),
    ("epsilon", r"\\epsilon\s*=\s*\\max", None, r"max |A| is A_{\max}, not \epsilon"),
    ("lambda", r"\\lambda\s*F\b", None, r"lambda is GAE's alone; TRPO's Lagrange multiplier is \nu"),
    ("alpha", r"\\alpha_s\b|\\alpha\s*=\s*\\max_s", None, "alpha is a step size; the TV distance is D_s, D"),
    ("w", r"Q_w\b|\\nabla_w\b|\bw\^\\top", None,
     r"w is the importance ratio; the compatible critic's weights are \phi"),
    ("zeta", r"\\mathbb E_\{s_0, z, w\}|\bw_\{0:T", None, r"the dynamics noise is \zeta, not w"),
    ("G_t", r"(?<![\^])\bG_t\s*=\s*\\sum[^$]*\\gamma", None, r"G_t is undiscounted; the discounted one is G^\gamma_t"),
    ("Z", r"\bZ\s*=\s*\\sum_s", None, r"Z is CEM's extra noise; a total mass is \lVert\rho_\pi\rVert_1"),
    ("eta", r"\\eta(?![_a-zA-Z])", ["08-trust-regions.md"],
     r"Chapter 8's return is discounted: \eta_\gamma (undiscounted \eta is Chapter 0's)"),
    ("J", r"\\nabla_\\theta J\(\\theta\) = \\nabla_\\theta\\, \\mathbb E[^$]*\\gamma\^t", None,
     r"an objective with gamma^t is J_\gamma"),
]


def book_lines(files):
    for path in BOOK:
        if files is None or path.name in files:
            for number, line in enumerate(path.read_text().splitlines(), 1):
                yield f"{path.relative_to(ROOT)}:{number}", line


@pytest.mark.parametrize("symbol, pattern, files, instead", RULES, ids=[f"{r[0]}:{r[1][:20]}" for r in RULES])
def test_no_second_meaning_in_the_book(symbol, pattern, files, instead):
    regex = re.compile(pattern)
    hits = [f"{where}: {line.strip()[:100]}" for where, line in book_lines(files) if regex.search(line)]
    assert not hits, f"{symbol}: {instead}\n" + "\n".join(hits)


def test_rules_apply_to_files_that_exist():
    names = {path.name for path in BOOK}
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
