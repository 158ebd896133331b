"""Pairs of submissions whose own code is suspiciously alike: a section of ``report.html``.

What is compared is what each student wrote: the source of the notebook's answer cells
(nbgrader's ``solution`` code cells), and of those only what the released template does not
already contain. The fingerprinting is copydetect's (winnowing, Schleimer, Wilkerson and
Aiken 2003), not ours:

    code   -> tokens (pygments); names become V, function names F, strings S; comments and
              whitespace dropped -- so renaming variables or rewriting comments changes nothing
    tokens -> hashes of every k-gram (k = NOISE characters of the filtered code)
    hashes -> the smallest in each window of (GUARANTEE - NOISE + 1): the fingerprints;
              a shared run of GUARANTEE filtered characters is always caught, one shorter than
              NOISE never is
    minus  -> every fingerprint of the released template's answer cells (copydetect's
              "boilerplate"): the signatures and docstrings every student starts from match nothing
    pair   -> for each of the two: the share of its fingerprinted code found in the other;
              the pair's score is the larger share (a short answer copied into a long one counts)

Matching is local (k-grams), so reordering functions does not hide a copy either. A pair is
listed when its score reaches the threshold (``DEFAULT_THRESHOLD``, chosen on the planted
cases of ``tests/fixtures/similarity``: see ``tests/test_similarity.py``) and both students wrote
at least ``MIN_OWN_CHARS`` filtered characters of their own (below that, any two short correct
answers look alike).

A listed pair is a reason to look at two notebooks side by side, not a finding: short
exercises have few correct answers, students study together, and the same textbook code is
everyone's model. The report says so.
"""

from __future__ import annotations

import html
import io
import json
from dataclasses import dataclass
from itertools import combinations
from pathlib import Path

NOISE = 25  # copydetect's noise threshold k: shorter shared runs are never matched
GUARANTEE = 25  # copydetect's guarantee threshold: longer shared runs are always matched
DEFAULT_THRESHOLD = 0.5
MIN_OWN_CHARS = 100  # filtered characters a student wrote beyond the template


def answer_code(notebook: Path | dict) -> str:
    """The source of the answer cells of a notebook (a path or its JSON), in notebook order."""
    nb = notebook if isinstance(notebook, dict) else json.loads(Path(notebook).read_text(encoding="utf-8"))
    parts = []
    for cell in nb.get("cells", []):
        meta = cell.get("metadata", {}).get("nbgrader", {})
        if cell.get("cell_type") == "code" and meta.get("solution"):
            source = cell.get("source", "")
            parts.append(source if isinstance(source, str) else "".join(source))
    return "\n\n".join(parts) + "\n"


def fingerprint(code: str, boilerplate=None):
    """copydetect's fingerprint of ``code`` (Python), without the ``boilerplate`` hashes."""
    from copydetect import CodeFingerprint

    return CodeFingerprint("answers.py", NOISE, GUARANTEE - NOISE + 1, boilerplate=boilerplate,
                           language="python", fp=io.StringIO(code))


def template_hashes(template_code: str):
    """Every k-gram hash of the template (window 1, as copydetect does for boilerplate)."""
    import numpy as np
    from copydetect import CodeFingerprint

    template = CodeFingerprint("template.py", NOISE, 1, language="python", fp=io.StringIO(template_code))
    return np.array(sorted(template.hashes))


@dataclass
class Pair:
    a: str
    b: str
    score: float  # the larger of the two shares
    share_a: float  # of a's fingerprinted code, the part found in b
    share_b: float
    code_a: str  # HTML: a's answers with the matching parts marked
    code_b: str


def own_chars(fp) -> int:
    """Filtered characters of a fingerprint that count (covered by a fingerprint not in the template)."""
    return int(fp.token_coverage)


def compare(codes: dict[str, str], template_code: str, threshold: float = DEFAULT_THRESHOLD,
            min_own_chars: int = MIN_OWN_CHARS) -> list[Pair]:
    """The pairs of ``codes`` (student -> answer code) scoring at least ``threshold``, best first.

    Every pair of students is compared (n (n - 1) / 2 comparisons of two fingerprint sets).
    """
    from copydetect import compare_files
    from copydetect.utils import highlight_overlap

    boilerplate = template_hashes(template_code)
    prints = {student: fingerprint(code, boilerplate) for student, code in sorted(codes.items())}
    pairs = []
    for a, b in combinations(prints, 2):
        fa, fb = prints[a], prints[b]
        if min(own_chars(fa), own_chars(fb)) < min_own_chars:
            continue
        _, (share_a, share_b), (slices_a, slices_b) = compare_files(fa, fb)
        score = float(max(share_a, share_b))
        if score < threshold or len(slices_a) == 0 or slices_a.shape[-1] == 0:
            continue
        marked_a, _ = highlight_overlap(fa.raw_code, slices_a, "<mark>", "</mark>", escape_html=True)
        marked_b, _ = highlight_overlap(fb.raw_code, slices_b, "<mark>", "</mark>", escape_html=True)
        pairs.append(Pair(a, b, score, float(share_a), float(share_b), marked_a, marked_b))
    return sorted(pairs, key=lambda p: (-p.score, p.a, p.b))


def class_codes(book) -> tuple[dict[str, str], str]:
    """(student -> answer code of the graded notebook, the template's answer code) of a class."""
    notebook, _ = book.notebook_cells()
    template = book.root / "release" / book.assignment / f"{notebook}.ipynb"
    codes = {}
    for student in sorted(book.students):
        graded = book.root / "autograded" / student / book.assignment / f"{notebook}.ipynb"
        if graded.exists():  # a submission that could not be graded has no code to compare
            codes[student] = answer_code(graded)
    return codes, answer_code(template)


SECTION_STYLE = """.pair{display:grid;grid-template-columns:1fr 1fr;gap:0.5rem;margin-bottom:1.5rem}
.pair pre{background:#f7f7f7;border:1px solid #ccc;padding:0.5rem;overflow-x:auto;font-size:0.85rem;margin:0}
.pair mark{background:#ffe08a;outline:1px dashed #8a6d00}"""


def html_section(pairs: list[Pair], n_compared: int, threshold: float = DEFAULT_THRESHOLD) -> str:
    """The report's section: what was compared, the pairs, the two answers side by side."""
    head = ("<h2>Similar code</h2>\n"
            f"<p>The answer cells of {n_compared} graded submissions were compared pair by pair "
            "(copydetect's winnowing fingerprints, with names, comments and the released template's own "
            f"lines left out). Pairs whose score reaches {threshold:.0%} are listed: the score is the larger "
            "share of one student's code that is also found in the other's.</p>\n"
            "<p><strong>A listed pair is a reason to look, not a finding.</strong> Short exercises have "
            "few correct answers, students may study together, and the book's code is everyone's model; "
            "read both notebooks, and talk to the students, before drawing any conclusion.</p>\n")
    if not pairs:
        return head + "<p>No pair reached the threshold.</p>\n"
    rows = "".join(f"<tr><td>{html.escape(p.a)}</td><td>{html.escape(p.b)}</td><td>{p.score:.0%}</td>"
                   f"<td>{p.share_a:.0%} / {p.share_b:.0%}</td></tr>" for p in pairs)
    parts = [head, "<table><thead><tr><th>student</th><th>student</th><th>score</th>"
             "<th>share of each found in the other</th></tr></thead>", f"<tbody>{rows}</tbody></table>\n"]
    for p in pairs:
        parts.append(f"<h3>{html.escape(p.a)} and {html.escape(p.b)}: {p.score:.0%}</h3>\n"
                     "<p>Matching code is marked (highlighted, with a dashed outline).</p>\n"
                     f"<div class='pair'><div><p>{html.escape(p.a)}</p><pre>{p.code_a}</pre></div>"
                     f"<div><p>{html.escape(p.b)}</p><pre>{p.code_b}</pre></div></div>\n")
    return "".join(parts)


def report_section(book, threshold: float = DEFAULT_THRESHOLD) -> str:
    """The similarity section of a class's report."""
    codes, template = class_codes(book)
    return html_section(compare(codes, template, threshold), len(codes), threshold)
