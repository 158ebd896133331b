"""Repair, in the written pages, the markup of the theme and of Sphinx that fails WCAG 2.1 AA.

tests/test_book.py audits every page with axe-core (rules of WCAG 2.0 and 2.1, levels A and
AA). What it found in markup the book does not write itself is repaired here, after the pages
are written, one small textual fix per problem; each fix says what axe reported and why the
change is right. A fix whose markup no longer appears (a newer theme) does nothing; the audit
then tells whether the new markup needs one.
"""

import re
from pathlib import Path

#: (what axe reported, pattern, replacement).
FIXES = (
    # label-content-name-mismatch (serious): the colour-mode button is named "Color mode", but
    # the titles of its three icons ("Light", "Dark", "System Settings") count as its visible
    # text, which a speech-input user would say to press it. The icons are decoration: hidden
    # from assistive technology, the button's name is its label alone.
    ("label-content-name-mismatch",
     re.compile(r'(<i class="theme-switch [^"]*" data-mode="\w+")\s+title="[^"]*"></i>'),
     r'\1 aria-hidden="true"></i>'),
    # aria-deprecated-role (minor): Sphinx marks each bibliography entry role="doc-biblioentry",
    # which ARIA 1.2 deprecates; the entries sit in a role="list", whose items are listitems.
    ("aria-deprecated-role",
     re.compile(r'role="doc-biblioentry"'),
     'role="listitem"'),
    # label-content-name-mismatch (serious): myst-nb names the toggle of a hidden cell "Toggle
    # hidden content" while it shows "Show code cell source"; without the label, the visible
    # text is its name.
    ("label-content-name-mismatch",
     re.compile(r'<summary aria-label="Toggle hidden content">'),
     "<summary>"),
    # scrollable-region-focusable (serious): a code block or an output wider than the page
    # scrolls, and a keyboard user can scroll it only if it can take the focus.
    ("scrollable-region-focusable",
     re.compile(r'<pre(?![^>]*tabindex)(?=[\s>])'),
     '<pre tabindex="0"'),
    ("scrollable-region-focusable",
     re.compile(r'<div class="output text_html"(?![^>]*tabindex)'),
     '<div class="output text_html" tabindex="0"'),
)


def repair(html):
    """The page with every fix applied; returns (new text, {rule: number of replacements})."""
    counts = {}
    for rule, pattern, replacement in FIXES:
        html, n = pattern.subn(replacement, html)
        if n:
            counts[rule] = counts.get(rule, 0) + n
    return html, counts


def repair_pages(app, exception):
    if exception is not None or app.builder.format != "html":
        return
    for page in Path(app.outdir).rglob("*.html"):
        text = page.read_text(encoding="utf-8")
        fixed, counts = repair(text)
        if counts:
            page.write_text(fixed, encoding="utf-8")


def setup(app):
    app.connect("build-finished", repair_pages)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
