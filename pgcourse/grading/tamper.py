"""Noticing submissions that changed the tests or the tools the tests rely on.

Three looks, each cheap, each reported as a reason in grades.csv:

* :func:`check_locked_cells` compares the submission's read-only cells (tests, given code)
  with the release. nbgrader's autograde restores edited ones from the gradebook and, with
  ``OverwriteCells.add_missing_cells``, puts deleted test cells back; here we say so.
* :func:`scan_code` reads the student's code (without running it) for assignments to,
  or deletions of, attributes of the modules the tests use — ``numpy.testing``,
  ``pgcourse.checks``, ``builtins``, ``torch`` — and for tools that do the same
  (``setattr``, ``unittest.mock``, ``sys.modules``, ``sys.setprofile``...).
* :func:`read_autograded` reads the graded notebook for what the kernel-side guard
  (guard.py) reported at run time, and for cells stopped by the time or memory limits.

Flags mean "a human should look", not "cheating": the grade stays what the restored tests
gave, and the instructor decides.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass, field
from pathlib import Path

from .guard import MARKER

PROTECTED_ROOTS = {"numpy", "np", "torch", "pgcourse", "checks", "builtins", "__builtins__", "nptest",
                   "testing", "math", "sys", "gymnasium", "gym"}
SUSPICIOUS_CALLS = {"setattr", "delattr"}
SUSPICIOUS_NAMES = {"sys.modules", "sys.setprofile", "sys.settrace", "sys._getframe", "unittest.mock",
                    "mock.patch", "importlib.reload", "events.register", "events.unregister",
                    "input_transformers_post", "builtins.__dict__", "gc.get_referrers", "gc.get_objects",
                    "threading.setprofile", "inspect.currentframe", "inspect.stack"}
# modules that let code read the tests' source or frames, or the process's memory
SUSPICIOUS_MODULES = {"unittest.mock", "mock", "ctypes", "linecache", "inspect", "gc"}


def _nbgrader(cell) -> dict:
    return cell.get("metadata", {}).get("nbgrader", {})


def check_locked_cells(submitted: Path, released: Path, source: Path) -> list[str]:
    """Flags for read-only cells of the release that the submission deleted or edited.

    A cell may match the release or the instructor's ``source`` (with its hidden tests).
    """
    import nbformat

    sub = nbformat.read(submitted, as_version=4)
    rel = nbformat.read(released, as_version=4)
    originals = {}
    for cell in nbformat.read(source, as_version=4).cells:
        originals[_nbgrader(cell).get("grade_id")] = cell.source
    by_id = {}
    for cell in sub.cells:
        grade_id = _nbgrader(cell).get("grade_id")
        if grade_id:
            by_id.setdefault(grade_id, []).append(cell)
    flags = []
    for cell in rel.cells:
        meta = _nbgrader(cell)
        if not meta.get("locked"):
            continue
        kind = "test cell" if meta.get("grade") else "read-only cell"
        found = by_id.get(meta["grade_id"], [])
        if not found:
            restored = " (restored by the grader)" if meta.get("grade") else " (not restored)"
            flags.append(f"deleted {kind} {meta['grade_id']}{restored}")
        elif any(c.source not in (cell.source, originals.get(meta["grade_id"])) or c.cell_type != cell.cell_type
                 for c in found):
            flags.append(f"edited {kind} {meta['grade_id']} (the original was run)")
        if len(found) > 1:
            flags.append(f"{kind} {meta['grade_id']} appears {len(found)} times")
    return flags


def _dotted(node) -> str:
    """'np.testing.assert_allclose' for an Attribute/Name chain, '' otherwise."""
    parts = []
    while isinstance(node, ast.Attribute):
        parts.append(node.attr)
        node = node.value
    if isinstance(node, ast.Name):
        parts.append(node.id)
        return ".".join(reversed(parts))
    if isinstance(node, ast.Call):  # e.g. get_ipython().events.unregister
        inner = _dotted(node.func)
        return ".".join([inner + "()", *reversed(parts)]) if inner else ""
    return ""


def _code_findings(source: str) -> list[str]:
    try:
        tree = ast.parse(source)
    except SyntaxError:
        return []  # IPython magics or a plain syntax error: the run will show it
    found = []
    for node in ast.walk(tree):
        targets = []
        if isinstance(node, (ast.Assign, ast.AugAssign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
        elif isinstance(node, ast.Delete):
            targets = node.targets
        for target in targets:
            name = _dotted(target.value if isinstance(target, ast.Subscript) else target)
            if "." in name and name.split(".")[0] in PROTECTED_ROOTS:
                found.append(f"replaces {name}")
            elif isinstance(target, ast.Subscript) and name in ("__builtins__", "sys.modules"):
                found.append(f"changes {name}[...]")
        if isinstance(node, ast.Call):
            name = _dotted(node.func)
            if name in SUSPICIOUS_CALLS and node.args:
                owner = _dotted(node.args[0]).split(".")[0]
                if owner in PROTECTED_ROOTS:
                    found.append(f"{name}() on {_dotted(node.args[0])}")
            elif any(name == s or name.endswith("." + s) or name.startswith(s + ".") for s in SUSPICIOUS_NAMES):
                found.append(f"calls {name}")
        if isinstance(node, ast.Import):
            found += [f"imports {a.name}" for a in node.names if a.name in SUSPICIOUS_MODULES]
        elif isinstance(node, ast.ImportFrom) and (node.module or "") in SUSPICIOUS_MODULES:
            found.append(f"imports from {node.module}")
    return found


def scan_code(submitted: Path) -> list[str]:
    """Flags for student code cells that patch what the tests rely on."""
    import nbformat

    nb = nbformat.read(submitted, as_version=4)
    flags = []
    for index, cell in enumerate(nb.cells):
        if cell.cell_type != "code" or _nbgrader(cell).get("locked"):
            continue  # locked cells are replaced by the originals anyway
        where = _nbgrader(cell).get("grade_id") or f"cell {index + 1}"
        for finding in dict.fromkeys(_code_findings(cell.source)):
            flags.append(f"{where} {finding}")
    return flags


@dataclass
class Found:
    flags: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    timeouts: list[str] = field(default_factory=list)  # "NAME took longer than its N s limit ..."
    cells: dict = field(default_factory=dict)  # cell name -> output.Explain's facts (seconds, error...)


def read_autograded(path: Path) -> Found:
    """What the graded notebook shows: guard reports (flags), the memory limit (notes), time
    limits (timeouts) and the facts output.Explain recorded for each cell."""
    import nbformat

    from .timing import cell_key

    found = Found()
    nb = nbformat.read(path, as_version=4)
    for index, cell in enumerate(nb.cells):
        if cell.cell_type != "code":
            continue
        where = _nbgrader(cell).get("grade_id") or f"cell {index + 1}"
        facts = cell.get("metadata", {}).get("pgcourse")
        if facts:
            found.cells[cell_key(cell) or where] = dict(facts, name=where, test=bool(_nbgrader(cell).get("grade")))
            if facts.get("timed_out"):
                took = f" (stopped after {facts['seconds']:.1f} s)" if facts.get("seconds") is not None else ""
                found.timeouts.append(f"{where} took longer than its {facts['limit']:g} s limit{took}")
        for output in cell.get("outputs", []):
            if output.get("output_type") == "stream" and MARKER in output.get("text", ""):
                for line in output["text"].splitlines():
                    if line.startswith(MARKER):
                        found.flags.append(f"at {where}: {line[len(MARKER):].strip()}")
            if output.get("output_type") == "error":
                if output.get("ename") == "MemoryError":
                    found.notes.append(f"{where} ran out of memory (limit reached)")
    found.flags = list(dict.fromkeys(found.flags))
    return found
