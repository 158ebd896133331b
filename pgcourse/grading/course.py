"""Temporary nbgrader course directories, and releasing assignments from them.

nbgrader works on a *course directory* (``source/``, ``release/``, ``submitted/``,
``autograded/``, ``feedback/`` and a gradebook database). The repository keeps only two of
them, ``solutions/`` (the source) and ``exercises/`` (the release); everything else — above
all the gradebook, which holds the hidden tests — lives in a temporary directory made here and
thrown away afterwards, so it can never be committed or reached by graded code.
"""

from __future__ import annotations

import filecmp
import json
import logging
import shutil
import sys
import tempfile
from pathlib import Path

from traitlets.config import Config

LOG = logging.getLogger("pgcourse.grading")


def assignment_names(solutions: Path) -> list[str]:
    """Names of the assignments in ``solutions`` (each a folder holding a notebook)."""
    return sorted(p.name for p in Path(solutions).iterdir() if p.is_dir() and any(p.glob("*.ipynb")))


def course_config(root: Path, db: Path, **sections) -> Config:
    """nbgrader configuration of the course directory ``root`` with its gradebook at ``db``.

    ``sections`` adds more configuration, e.g. ``Execute={"timeout": 10}``.
    """
    c = Config()
    c.CourseDirectory.root = str(root)
    c.CourseDirectory.source_directory = "source"
    c.CourseDirectory.release_directory = "release"
    c.CourseDirectory.db_url = f"sqlite:///{db}"
    c.CourseDirectory.course_id = ""
    for section, values in sections.items():
        for key, value in values.items():
            setattr(getattr(c, section), key, value)
    return c


def configure_course_tools(config: Config) -> Config:
    """The course's settings of nbgrader's tools, in ``config``: the one place they are written.

    Used by the grader (:func:`feedback_converter`) and by the ``nbgrader_config.py`` of a
    class's course folder (classbook.py), so that ``nbgrader generate_feedback`` and
    ``nbgrader export`` run there give what ``pgcourse grade`` gives:

    * feedback pages with the course's template (feedback.py) and without the hidden tests
      (nbgrader leaves them in by default: upstream issues #917 and #1363);
    * ``grades.csv`` with the course's columns (grades_csv.py).
    """
    import os

    import nbgrader
    from nbconvert.preprocessors import CSSHTMLHeaderPreprocessor
    from nbgrader.preprocessors import ClearHiddenTests

    from .feedback import TEMPLATE, TEMPLATES, GetGradesAndPending

    config.GenerateFeedback.preprocessors = [GetGradesAndPending, ClearHiddenTests, CSSHTMLHeaderPreprocessor]
    config.HTMLExporter.template_name = TEMPLATE
    nbgrader_templates = os.path.join(os.path.dirname(nbgrader.__file__), "server_extensions", "formgrader", "templates")
    config.HTMLExporter.extra_template_basedirs = [str(TEMPLATES), nbgrader_templates]
    config.ExportApp.plugin_class = "pgcourse.grading.grades_csv.GradesCsv"
    return config


def feedback_converter(config: Config, coursedir):
    """nbgrader's GenerateFeedback, configured as the course's (:func:`configure_course_tools`)."""
    from nbgrader.converters import GenerateFeedback

    converter = GenerateFeedback(coursedir=coursedir, config=configure_course_tools(config))
    converter.force = True
    converter.log.setLevel(logging.ERROR)
    return converter


def _alembic_head() -> str:
    """The gradebook schema revision, read from nbgrader's migration scripts in this process."""
    import nbgrader
    from alembic.script import ScriptDirectory

    return ScriptDirectory(str(Path(nbgrader.__file__).parent / "alembic")).get_current_head()


def fast_gradebooks() -> None:
    """Make new gradebooks cheap: nbgrader starts the ``alembic`` command to learn the schema
    revision each time it creates one (seconds on a busy machine); the same answer comes from
    alembic's Python API in milliseconds.

    Upstream: ``nbgrader.api.get_alembic_version`` runs ``alembic heads`` in a subprocess
    (since jupyter/nbgrader#764, which brought alembic in; no upstream issue asks to change it).
    tests/test_grading_upstream.py fails if that function goes or its answer differs from ours.
    """
    import nbgrader.api

    nbgrader.api.get_alembic_version = _alembic_head


def skip_iri_grammar() -> None:
    """Keep jsonschema from compiling its IRI grammar in this process (about a second of CPU).

    jsonschema imports ``rfc3987_syntax`` for its ``iri`` format checker, which builds a lark
    grammar when jsonschema is imported (upstream: python-jsonschema/jsonschema#1428; #1521
    proposes a lazily loading fork). nbformat's notebook schema has no ``iri`` format, so nothing is
    lost. Called only where the process is ours: at the start of a worker process (worker.py)
    and of the ``pgcourse`` commands that read notebooks (cli.py); tests/test_grading_upstream.py fails when jsonschema stops
    importing the module (then this can go) or when a notebook stops validating without it.
    """
    sys.modules.setdefault("rfc3987_syntax", None)


def _quiet_nbgrader_log(converter) -> None:
    converter.log.setLevel(logging.WARNING)


def generate(solutions: Path, name: str, root: Path, db: Path) -> Path:
    """Run nbgrader's ``generate_assignment`` on ``solutions/name`` in the course ``root``.

    The instructor folder is copied to ``root/source/name`` first (nbgrader must not write near
    the real one). Returns ``root/release/name``; the hidden tests are now in the gradebook ``db``.
    """
    from nbgrader.converters import GenerateAssignment
    from nbgrader.coursedir import CourseDirectory

    fast_gradebooks()
    source = Path(solutions) / name
    if not any(source.glob("*.ipynb")):
        raise FileNotFoundError(f"no instructor notebook in {source}")
    shutil.copytree(source, Path(root) / "source" / name, ignore=_ignore_checkpoints, dirs_exist_ok=True)
    for notebook in (Path(root) / "source" / name).glob("*.ipynb"):
        with_stable_cell_ids(notebook)
    config = course_config(root, db)
    coursedir = CourseDirectory(config=config)
    coursedir.assignment_id = name
    converter = GenerateAssignment(coursedir=coursedir, config=config)
    converter.force = True
    converter.create_assignment = True
    _quiet_nbgrader_log(converter)
    converter.start()
    return Path(root) / "release" / name


def with_stable_cell_ids(path: Path) -> None:
    """Give the cells of the notebook at ``path`` ids if they have none (nbformat < 4.5).

    nbformat would make up random ones when it reads the file, and then a release (or a
    staged submission) would differ each time it is made.
    """
    nb = json.loads(Path(path).read_text(encoding="utf-8"))
    if nb.get("nbformat") != 4 or all("id" in cell for cell in nb.get("cells", [])):
        return
    for index, cell in enumerate(nb["cells"]):
        cell.setdefault("id", f"cell-{index}")
    nb["nbformat_minor"] = max(nb.get("nbformat_minor", 0), 5)
    Path(path).write_text(json.dumps(nb, indent=1, ensure_ascii=False) + "\n", encoding="utf-8")


def _ignore_checkpoints(directory, names):
    return [n for n in names if n in (".ipynb_checkpoints", "__pycache__")]


def release(names=None, solutions="solutions", exercises="exercises") -> list[str]:
    """Regenerate ``exercises/<name>/`` from ``solutions/<name>/`` for ``names`` (default: all).

    Each assignment is generated in a throw-away course directory with its own throw-away
    gradebook; the released folder then replaces ``exercises/<name>/``. nbgrader's output is a
    pure function of the instructor notebook, so releasing twice gives identical bytes.
    Returns the names released.
    """
    solutions, exercises = Path(solutions), Path(exercises)
    names = list(names) if names else assignment_names(solutions)
    for name in names:
        with tempfile.TemporaryDirectory(prefix="pgcourse-release-") as tmp:
            released = generate(solutions, name, Path(tmp) / "course", Path(tmp) / "gradebook.db")
            target = exercises / name
            if target.exists():
                shutil.rmtree(target)
            shutil.copytree(released, target)
            LOG.info("released %s -> %s", name, target)
    return names


def same_tree(a: Path, b: Path) -> list[str]:
    """Relative paths that differ between the folders ``a`` and ``b`` (empty if identical)."""
    differences = []

    def walk(cmp: filecmp.dircmp, prefix: str) -> None:
        differences.extend(prefix + n for n in cmp.left_only + cmp.right_only + cmp.funny_files)
        _, mismatch, errors = filecmp.cmpfiles(cmp.left, cmp.right, cmp.common_files, shallow=False)
        differences.extend(prefix + n for n in mismatch + errors)
        for sub, subcmp in cmp.subdirs.items():
            walk(subcmp, prefix + sub + "/")

    walk(filecmp.dircmp(a, b, ignore=["__pycache__", ".ipynb_checkpoints"]), "")
    return sorted(differences)
