"""The class report: ``OUT/report.html`` and the short text the grader prints.

What an instructor looks at the morning after a deadline: how the totals are spread, which
test cells most students fail and with what message (the first line only; a hidden test's code
never appears), which submissions need a human look and why, and which cells were slowest
against their time limits, and which pairs of submissions have suspiciously similar code
(similarity.py). Everything is in the one HTML file (the histogram is an embedded
PNG); the page loads nothing from anywhere.

Failures are counted by their kind, not their exact text: two students whose code is wrong in
the same way rarely get the same numbers in the message. The kind of a failure is the case
label of a hidden test (``hidden test, <case>:`` from ``checks.case``) or, without one, the
message with its numbers masked (:func:`failure_kind`); each kind is shown with one example.

Until every written answer is graded by hand, the totals (median, mean, histogram) are the
autograded points out of the autograded maximum, and the report says how many written
answers are still pending: a pending answer is not a zero.
"""

from __future__ import annotations

import base64
import html
import io
import re
from collections import Counter
from pathlib import Path

NO_ERROR = "no error shown (partial credit or an earlier cell failed)"
CASE_LABEL = re.compile(r"hidden test, [^:]+:")
NUMBER = re.compile(r"(?<![\w.])[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


def failure_kind(message: str) -> str:
    """What a failure message says, without what differs between students: up to the case
    label of a hidden test if it has one, else the message with each number replaced by #."""
    label = CASE_LABEL.search(message)
    if label:
        return message[:label.end()] + " ..."
    return NUMBER.sub("#", message)


def cell_stats(book, rows: list[dict]) -> list[dict]:
    """Per graded cell: points, pass rate, mean, pending count and the most common failure
    (among the graded submissions; the failed ones count as 0 in the pass rate)."""
    _, cells = book.notebook_cells()
    stats = []
    for name, points, manual in cells:
        scores = [float(r[name]) for r in rows]
        pending = sum(name in r["manual_pending"].split() for r in rows)
        failures, examples = Counter(), {}
        for r in rows:
            if manual or float(r[name]) >= points:
                continue
            info = book.students.get(r["student"], {})
            if info.get("status") == "failed":
                continue  # not graded at all: listed with its reason under "Needs a look"
            message = info.get("cells", {}).get(name, {}).get("error") or NO_ERROR
            kind = failure_kind(message)
            failures[kind] += 1
            examples.setdefault(kind, message)
        common, count = failures.most_common(1)[0] if failures else ("", 0)
        stats.append({"name": name, "points": points, "manual": manual, "n": len(rows),
                      "passed": sum(s >= points for s in scores), "mean": sum(scores) / max(1, len(scores)),
                      "pending": pending, "failure": examples.get(common, ""), "failure_count": count,
                      "failures": [(kind, n, examples[kind]) for kind, n in failures.most_common(3)]})
    return stats


def totals(book, rows: list[dict]) -> tuple[list[float], float, str]:
    """(each student's points, their maximum, what they are): the totals, or the autograded
    points only while written answers are still to grade by hand."""
    _, cells = book.notebook_cells()
    pending = sum(bool(r["manual_pending"]) for r in rows)
    if not pending:
        return [float(r["total"]) for r in rows], sum(points for _, points, _ in cells), "total"
    auto = [name for name, _, manual in cells if not manual]
    hand = sum(points for _, points, manual in cells if manual)
    return ([sum(float(r[name]) for name in auto) for r in rows], sum(p for _, p, m in cells if not m),
            f"autograded points; written answers ({hand:g} points) still to grade by hand for "
            f"{pending} of {len(rows)} students, not counted yet")


def slowest_cells(book, n: int = 10) -> list[tuple[str, str, float, float]]:
    """(student, cell, seconds, limit) of the slowest cells of the class."""
    found = []
    for student, info in book.students.items():
        for key, facts in info.get("cells", {}).items():
            if facts.get("seconds") is not None:
                found.append((student, facts.get("name", key), float(facts["seconds"]), float(facts["limit"])))
    return sorted(found, key=lambda t: -t[2])[:n]


def histogram_png(totals: list[float], maximum: float, what: str = "total") -> str:
    """A histogram of the totals (``what`` they are) as a base64 PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 2.6), dpi=100)
    bins = min(20, max(1, int(maximum))) if maximum > 0 else 1
    ax.hist(totals, bins=bins, range=(0, maximum or 1), color="#3b6ea8", edgecolor="white")
    ax.set_xlabel(f"{what.split(';')[0]} (of {maximum:g})")
    ax.set_ylabel("students")
    ax.yaxis.get_major_locator().set_params(integer=True)
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png")
    plt.close(fig)
    return base64.b64encode(buffer.getvalue()).decode()


def text_histogram(totals: list[float], maximum: float, bins: int = 5) -> list[str]:
    if not totals or maximum <= 0:
        return []
    width = maximum / bins
    counts = [0] * bins
    for t in totals:
        counts[min(bins - 1, int(t / width))] += 1
    lines = []
    for i, c in enumerate(counts):
        closing = "]" if i == bins - 1 else ")"
        lines.append(f"  [{i * width:g}, {(i + 1) * width:g}{closing}  {'#' * c} {c}")
    return lines


def text_summary(book, rows: list[dict]) -> str:
    """The short version of the report, for the terminal."""
    if not rows:
        return ""
    points, maximum, what = totals(book, rows)
    lines = [f"totals ({what}, of {maximum:g}):", *text_histogram(points, maximum)]
    for st in cell_stats(book, rows):
        if st["manual"]:
            lines.append(f"  {st['name']}: written answer, {st['pending']} of {st['n']} still to grade by hand")
            continue
        line = f"  {st['name']}: {st['passed']} of {st['n']} full marks"
        if st["failure"]:
            line += f"; most common failure ({st['failure_count']}), e.g.: {st['failure'][:120]}"
        lines.append(line)
    slow = slowest_cells(book, 3)
    if slow:
        lines.append("slowest cells: " + ", ".join(f"{s} {c} {t:.1f} s (limit {l:g} s)" for s, c, t, l in slow))
    return "\n".join(lines)


def run_summary(outcomes, rows: list[dict], n_students: int, seconds: float, job, reference=None) -> str:
    """What this grading run did: counts, the time limits it measured, who needs a look.

    ``outcomes`` are grade.Outcome of this run, ``job`` its worker.Job and ``reference`` the
    timing.Reference it measured (None if it graded nothing).
    """
    counts = {s: sum(r["status"] == s for r in rows) for s in ("graded", "flagged", "failed")}
    lines = [f"{len(outcomes)} of {n_students} submissions graded in this run ({seconds:.1f} s); "
             f"class total: {counts['graded']} graded, {counts['flagged']} flagged, {counts['failed']} failed."]
    if reference is not None:
        raised = {k: v for k, v in reference.limits.items() if v > job.cell_timeout}
        source = (f"reused the {reference.label()} (same instructor notebook, machine, --jobs and limits; "
                  if reference.reused else "measured on the instructor notebook (")
        lines.append(f"time limits: {source}{reference.copies} at once, "
                     f"{reference.seconds:.1f} s): {job.cell_timeout:g} s per cell"
                     + (", " + ", ".join(f"{k} {v:g} s" for k, v in raised.items()) if raised else "")
                     + f"; {reference.submission_timeout:g} s per submission")
        for problem in reference.problems:
            lines.append(f"  WARNING reference run: {problem} (fix solutions/: its own tests fail here)")
    for o in sorted(outcomes, key=lambda o: o.student):
        if o.status != "graded":
            lines.append(f"  {o.status:<8} {o.student}: {'; '.join(o.reasons)}")
    over = [(o.student, r) for o in outcomes for r in o.reasons if "time limit" in r and o.status == "graded"]
    for student, reason in over:
        lines.append(f"  timeout  {student}: {reason}")
    slow = sorted((o for o in outcomes if o.seconds), key=lambda o: -o.seconds)[:3]
    if slow:
        lines.append("slowest: " + ", ".join(f"{o.student} {o.seconds:.1f} s" for o in slow))
    if not job.fence:
        lines.append("note: student code ran as this user and could read this user's files: the "
                     "fence needs root and namespaces (see README, For instructors).")
    return "\n".join(lines)


def _table(header: list[str], body: list[list[str]]) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    rows = "".join("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in row) + "</tr>" for row in body)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>"


STYLE = """body{font-family:system-ui,sans-serif;max-width:60rem;margin:2rem auto;padding:0 1rem;color:#222}
table{border-collapse:collapse;margin:0.5rem 0 1.5rem}td,th{border:1px solid #ccc;padding:0.25rem 0.5rem;
text-align:left;vertical-align:top}th{background:#f0f0f0}td{overflow-wrap:anywhere}h2{margin-top:2rem}"""


def write_report(book, rows: list[dict], path: Path) -> None:
    """Write the class report of ``book`` (with the rows of grades.csv) to ``path``."""
    points, maximum, what = totals(book, rows) if rows else ([], 0.0, "total")
    counts = Counter(r["status"] for r in rows)
    parts = [f"<h1>{html.escape(book.assignment)}: class report</h1>",
             f"<p>{len(rows)} students: {counts['graded']} graded, {counts['flagged']} flagged, "
             f"{counts['failed']} failed.</p>"]
    if rows:
        ordered = sorted(points)
        median, mean = ordered[len(ordered) // 2], sum(points) / len(points)
        parts.append("<h2>Totals</h2>")
        parts.append(f'<img alt="histogram of the {html.escape(what.split(";")[0])}: median {median:g} of '
                     f'{maximum:g}" src="data:image/png;base64,{histogram_png(points, maximum, what)}">')
        parts.append(f"<p>median {median:g} of {maximum:g}; mean {mean:.2f} ({html.escape(what)})</p>")
    body = []
    for st in cell_stats(book, rows):
        if st["manual"]:
            body.append([st["name"], f"{st['points']:g}", "graded by hand", f"{st['mean']:.2f}",
                         f"{st['pending']} still to grade by hand"])
        else:
            failure = "; ".join(f"{kind} ({n})" + (f", e.g. {example}" if example != kind else "")
                                for kind, n, example in st["failures"])
            body.append([st["name"], f"{st['points']:g}", f"{st['passed']} of {st['n']} ({st['passed'] / max(1, st['n']):.0%})",
                         f"{st['mean']:.2f}", failure])
    parts += ["<h2>Cells</h2>", _table(["cell", "points", "full marks", "mean", "most common failures (kind, number of students, an example)"], body)]
    attention = [[r["student"], r["status"], r["reason"]] for r in rows if r["status"] != "graded"]
    attention += [[r["student"], r["status"], r["reason"]] for r in rows
                  if r["status"] == "graded" and "time limit" in r["reason"]]
    parts += ["<h2>Needs a look</h2>",
              _table(["student", "status", "reason"], attention) if attention else "<p>Nothing flagged or failed.</p>"]
    slow = slowest_cells(book)
    parts += ["<h2>Slowest cells</h2>",
              _table(["student", "cell", "seconds", "limit (s)"], [[s, c, f"{t:.1f}", f"{l:g}"] for s, c, t, l in slow])]
    reference = book.reference
    if reference:
        limits = reference.get("limits", {})
        parts.append("<h2>Time limits</h2>")
        parts.append(f"<p>From the last reference run of the instructor notebook ({reference.get('copies')} "
                     f"at once, {reference.get('seconds', 0):.1f} s); other cells get the default limit. "
                     f"Whole submission: {reference.get('submission_timeout', 0):g} s.</p>")
        times = reference.get("times", {})
        slowest = sorted(times, key=lambda k: -times[k])[:10]
        parts.append(_table(["cell", "instructor (s)", "limit (s)"],
                            [[k, f"{times[k]:.1f}", f"{limits.get(k, 0):g}"] for k in slowest]))
        for problem in reference.get("problems", []):
            parts.append(f"<p><strong>Warning:</strong> {html.escape(problem)}</p>")
    from .similarity import SECTION_STYLE, report_section

    parts.append(report_section(book))
    page = ("<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
            f"<title>{html.escape(book.assignment)}: class report</title><style>{STYLE}\n{SECTION_STYLE}</style></head>\n<body>\n"
            + "\n".join(parts) + "\n</body></html>\n")
    Path(path).write_text(page, encoding="utf-8")
