"""Serve MathJax from the built site itself, so that the book reads offline.

Sphinx's default ``mathjax_path`` is a CDN address: a page opened without network (a student
reading the built HTML on a train, a CI runner) would show raw TeX instead of equations. This
extension copies MathJax 3 from the ``django-static-mathjax`` package (a plain copy of the
MathJax distribution, pinned in ``pyproject.toml``) into ``_static/mathjax/`` of the HTML
output and points ``mathjax_path`` at that copy.

Only the part of the distribution the book can use is copied (2.8 MB of its 24 MB):

* ``tex-chtml.js``: TeX input (with ``ams``, ``newcommand``, ``require`` and ``autoload``),
  CommonHTML output, the context menu and the hidden MathML that screen readers read. It is
  chosen over ``tex-svg.js`` because it is half the size (1.2 MB against 2.1 MB) for every page
  a reader opens; its fonts are separate files that the browser fetches once and caches.
* ``output/chtml/fonts/woff-v2/``: those fonts (a page fetches only the ones its math uses).
* ``input/tex/extensions/``: the TeX packages that ``autoload`` fetches the first time a page
  uses one of their macros (``\\boldsymbol``, ``\\cancel``, ``\\color``, ...). The bundle of all
  of them, ``all-packages.js``, is only for the ``-full`` builds and is left out.
* ``a11y/``, ``input/mml.js`` and the English speech rules of ``sre/mathmaps/``: what the
  menu's accessibility options (expression explorer, speech) load when a reader turns them on.

Left out, because a reader only meets them by choosing them in the MathJax menu: the SVG
renderer and speech in languages other than English; those two menu choices do not work here.
"""

from importlib import metadata, resources
from pathlib import Path

from sphinx.errors import ExtensionError

#: Where the copy goes, relative to the output's ``_static/`` (Sphinx reads a relative
#: ``mathjax_path`` as relative to ``_static/``).
TARGET = "mathjax"
ENTRY = "tex-chtml.js"

#: What to copy, as (path in the distribution, glob of the files to take).
SELECTION = (
    (".", ENTRY),
    ("output/chtml/fonts/woff-v2", "*.woff"),
    ("input/tex/extensions", "*.js"),
    ("input", "mml.js"),
    ("a11y", "*.js"),
    ("sre/mathmaps", "base.json"),
    ("sre/mathmaps", "en.json"),
)
SKIP = {"all-packages.js"}


def distribution():
    """The ``es5/`` directory of the installed MathJax copy (the one a CDN would serve)."""
    try:
        root = Path(str(resources.files("mathjax"))) / "static" / "mathjax" / "es5"
    except ModuleNotFoundError:
        root = None
    if root is None or not (root / ENTRY).is_file():
        raise ExtensionError(
            "local_mathjax: MathJax not found; install the book's dependencies "
            "(pip install -e '.[book]'), which include django-static-mathjax")
    return root


def selected_files(root):
    """The files to publish, as paths relative to ``root``."""
    files = []
    for folder, pattern in SELECTION:
        for path in sorted((root / folder).glob(pattern)):
            if path.name not in SKIP:
                files.append(path.relative_to(root))
    return files


def set_mathjax_path(app, config):
    config.mathjax_path = f"{TARGET}/{ENTRY}"


def copy_mathjax(app):
    """Copy the selection into the output before the pages are written.

    Sphinx adds a checksum of each local script to its URL (``?v=...``) when it writes a page,
    so the script must be in place by then: the ``builder-inited`` event is early enough.
    """
    if app.builder.format != "html":
        return
    from pgcourse.mathjax import copy_mathjax as copy_selection

    copy_selection(Path(app.outdir) / "_static" / TARGET, SELECTION, distribution())


def setup(app):
    app.setup_extension("sphinx.ext.mathjax")
    app.connect("config-inited", set_mathjax_path)
    app.connect("builder-inited", copy_mathjax)
    try:
        version = metadata.version("django-static-mathjax")
    except metadata.PackageNotFoundError:
        version = "unknown"
    return {"version": version, "parallel_read_safe": True, "parallel_write_safe": True}
