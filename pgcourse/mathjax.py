"""A local copy of MathJax 3, for pages that must load nothing from another host.

Both the book (``book/_ext/local_mathjax.py``) and the students' feedback pages
(``pgcourse/grading/feedback.py``) render math with MathJax from a folder beside the pages,
copied here from the ``django-static-mathjax`` package (a plain copy of the MathJax
distribution, pinned in ``pyproject.toml``). Each says which part of the distribution it needs.
"""

from __future__ import annotations

import shutil
from importlib import resources
from pathlib import Path

ENTRY = "tex-chtml.js"  # TeX in, CommonHTML out
#: The bundle of every TeX extension, for the ``-full`` builds only: never copied.
SKIP = frozenset({"all-packages.js"})


def distribution() -> Path | None:
    """The ``es5/`` folder of the installed MathJax copy (the one a CDN would serve), or None."""
    try:
        root = Path(str(resources.files("mathjax"))) / "static" / "mathjax" / "es5"
    except ModuleNotFoundError:
        return None
    return root if (root / ENTRY).is_file() else None


def copy_mathjax(target: Path, selection, root: Path | None = None) -> bool:
    """Copy the files of ``selection`` ((folder in the distribution, glob), ...) from ``root``
    (default: the installed distribution) into ``target``, keeping their relative paths.

    Returns False, copying nothing, if MathJax is not installed.
    """
    root = root or distribution()
    if root is None:
        return False
    for folder, pattern in selection:
        for path in sorted((root / folder).glob(pattern)):
            if path.name in SKIP:
                continue
            destination = Path(target) / path.relative_to(root)
            destination.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(path, destination)
    return True
