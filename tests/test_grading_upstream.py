"""The grader works around two upstream behaviours (pgcourse/grading/course.py); each test here
fails when the behaviour it works around changes, so that the workaround is reviewed then.

* ``fast_gradebooks`` replaces ``nbgrader.api.get_alembic_version``, which runs the ``alembic``
  command in a subprocess each time a gradebook is made.
* ``skip_iri_grammar`` keeps jsonschema from importing ``rfc3987_syntax`` (a lark grammar
  compiled at import) in the grader's own processes.
"""

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

pytestmark = pytest.mark.xdist_group("grading")


def run_python(code: str) -> str:
    """Run ``code`` in a fresh interpreter (nothing patched yet); its standard output.

    The environment's scripts (``alembic``) are on its PATH, as in an activated environment."""
    path = os.pathsep.join([str(Path(sys.executable).parent), os.environ.get("PATH", "")])
    done = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True,
                          env={**os.environ, "PATH": path})
    assert done.returncode == 0, done.stderr
    return done.stdout.strip()


def test_nbgrader_still_asks_alembic_for_the_schema_revision_and_ours_is_its_answer():
    from pgcourse.grading.course import _alembic_head

    # upstream's own function, unpatched, in a process of its own
    upstream = run_python("""
        import nbgrader.api
        print(nbgrader.api.get_alembic_version())
    """)
    assert upstream and upstream == _alembic_head()


def test_nbgrader_still_gets_the_revision_through_the_patched_function(tmp_path):
    """If nbgrader stopped calling get_alembic_version, replacing it would do nothing."""
    calls = run_python(f"""
        import nbgrader.api
        from pgcourse.grading.course import fast_gradebooks
        fast_gradebooks()
        patched, calls = nbgrader.api.get_alembic_version, []
        nbgrader.api.get_alembic_version = lambda: calls.append(1) or patched()
        with nbgrader.api.Gradebook("sqlite:///{tmp_path / 'gradebook.db'}") as gb:
            pass
        print(len(calls))
    """)
    assert int(calls) >= 1


def test_jsonschema_still_imports_rfc3987_syntax_when_imported():
    """When this fails, jsonschema no longer imports the grammar eagerly: skip_iri_grammar can go."""
    loaded = run_python("""
        import sys
        import jsonschema
        print(sys.modules.get("rfc3987_syntax") is not None)
    """)
    assert loaded == "True"


def test_notebooks_still_validate_without_rfc3987_syntax():
    checked = run_python("""
        import nbformat
        from pgcourse.grading.course import skip_iri_grammar
        skip_iri_grammar()
        nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell("x = 1")])
        nbformat.validate(nb)
        nb.cells[0]["cell_type"] = "nonsense"
        try:
            nbformat.validate(nb)
            print("an invalid notebook passed")
        except nbformat.ValidationError:
            print("validated")
    """)
    assert checked == "validated"


def test_the_iri_grammar_is_skipped_only_where_the_grader_asks():
    """Importing the grading package leaves jsonschema alone (it used to disable it at import)."""
    loaded = run_python("""
        import sys
        import pgcourse.grading.grade, pgcourse.grading.check, pgcourse.grading.worker
        import jsonschema
        print(sys.modules.get("rfc3987_syntax") is not None)
    """)
    assert loaded == "True"
