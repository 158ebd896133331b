"""Text the book shows from the package itself, so that a chapter's cell says what it shows.

An algorithm module opens with its pseudocode in its docstring (DESIGN.md); a chapter that
prints it calls ``pgcourse.pseudocode(ddpg)`` rather than cutting the docstring apart in the
cell, and the reader sees what the cell does before what it prints.
"""

import inspect
import re
import textwrap

__all__ = ["pseudocode"]

# The line that opens the literal block: "Pseudocode::" or "Pseudocode (batched; ...)::".
_OPENING = re.compile(r"^\s*Pseudocode\b[^\n]*::\s*$", re.MULTILINE)


def pseudocode(obj):
    """The pseudocode block of ``obj``'s docstring (a module, class or function), dedented.

    The block is the reStructuredText literal block after the line ``Pseudocode...::``: every
    line indented deeper than that line (blank lines inside it included), up to the first line
    that is not. Raises ``ValueError`` when the docstring has no such block.
    """
    doc = inspect.getdoc(obj) or ""
    opening = _OPENING.search(doc)
    if opening is None:
        name = getattr(obj, "__name__", repr(obj))
        raise ValueError(f"the docstring of {name} has no 'Pseudocode::' block")
    opening_indent = len(opening.group(0)) - len(opening.group(0).lstrip())
    block = []
    for line in doc[opening.end():].lstrip("\n").splitlines():
        if line.strip() and len(line) - len(line.lstrip()) <= opening_indent:
            break
        block.append(line)
    # dedent, not inspect.cleandoc: cleandoc strips the first line on its own and would
    # lift the lines nested under it when it is the least indented one
    return textwrap.dedent("\n".join(block)).strip("\n").rstrip()
