"""The publishing workflow (.github/workflows/book.yml) is valid and does what the README says.

On every push to main it must run the test suite, build the book and deploy the built site,
``_build/html``, to GitHub Pages, using only GitHub's own actions. A YAML error, a typo in an
action's name or a step that silently stopped running would otherwise show up only after the
next push, as a site that is no longer updated.
"""

import pathlib
import re

import pytest
import yaml

ROOT = pathlib.Path(__file__).resolve().parents[1]
WORKFLOW = ROOT / ".github" / "workflows" / "book.yml"
OFFICIAL = {"actions/checkout", "actions/setup-python", "actions/upload-pages-artifact",
            "actions/deploy-pages"}


@pytest.fixture(scope="module")
def workflow():
    return yaml.safe_load(WORKFLOW.read_text())


def steps(job):
    return job.get("steps") or []


def uses(step):
    """'owner/name' of the action a step uses (None for a `run` step), and its version."""
    if "uses" not in step:
        return None, None
    name, _, version = step["uses"].partition("@")
    return name, version


def test_is_a_mapping_with_jobs(workflow):
    assert isinstance(workflow, dict), "the workflow file must be a YAML mapping"
    assert isinstance(workflow.get("jobs"), dict) and workflow["jobs"], "no jobs"


def test_runs_on_push_to_main(workflow):
    # YAML 1.1 (PyYAML) reads the bare key `on` as the boolean True.
    triggers = workflow.get("on", workflow.get(True))
    assert isinstance(triggers, dict) and "push" in triggers, "must run on push"
    assert triggers["push"]["branches"] == ["main"], "must deploy from main only"


def test_pages_permissions_and_concurrency(workflow):
    permissions = workflow["permissions"]
    assert permissions["pages"] == "write" and permissions["id-token"] == "write"
    assert permissions.get("contents") in ("read", None), "a deployment needs no write access to the code"
    assert workflow["concurrency"]["group"], "deployments must not overlap"


def test_only_official_actions_pinned_to_a_version(workflow):
    used = [uses(step) for job in workflow["jobs"].values() for step in steps(job)]
    used = [(name, version) for name, version in used if name]
    assert {name for name, _ in used} == OFFICIAL, f"actions used: {sorted(n for n, _ in used)}"
    for name, version in used:
        assert re.fullmatch(r"v\d+", version), f"{name} must be pinned to a major version, got {version!r}"


def test_build_job_tests_builds_and_uploads_the_site(workflow):
    build = next(job for job in workflow["jobs"].values()
                 if any(uses(s)[0] == "actions/upload-pages-artifact" for s in steps(job)))
    order = [uses(s)[0] or s["run"] for s in steps(build)]
    assert order[0] == "actions/checkout", "the repository must be checked out first"
    setup = next(s for s in steps(build) if uses(s)[0] == "actions/setup-python")
    assert str(setup["with"]["python-version"]) == "3.11", "pyproject.toml requires Python 3.11"

    test_at = next(i for i, c in enumerate(order) if isinstance(c, str) and re.search(r"\bmake test\b", c))
    book_at = next(i for i, c in enumerate(order) if isinstance(c, str) and re.search(r"\bmake book\b", c))
    upload_at = order.index("actions/upload-pages-artifact")
    assert test_at < book_at < upload_at, f"expected test, then book, then upload; got {order}"

    pdf_at = next(i for i, c in enumerate(order) if isinstance(c, str) and re.search(r"\bmake pdf\b", c))
    assert book_at < pdf_at < upload_at, f"the PDF must be made after the book and before the upload; got {order}"
    assert "_build/html/" in order[pdf_at], "the PDF must be copied into the uploaded site"

    upload = steps(build)[upload_at]
    assert upload["with"]["path"].rstrip("/") == "_build/html", "the site jupyter-book builds is _build/html"


def test_deploy_job_follows_the_build(workflow):
    jobs = workflow["jobs"]
    deploy_name, deploy = next((name, job) for name, job in jobs.items()
                               if any(uses(s)[0] == "actions/deploy-pages" for s in steps(job)))
    build_name = next(name for name, job in jobs.items()
                      if any(uses(s)[0] == "actions/upload-pages-artifact" for s in steps(job)))
    needs = deploy.get("needs")
    assert build_name in ([needs] if isinstance(needs, str) else needs or []), \
        "the deployment must wait for the build (and its tests)"
    assert deploy["environment"]["name"] == "github-pages"


def test_make_book_writes_where_the_workflow_uploads():
    # The Makefile builds the repository root with jupyter-book, whose HTML lands in _build/html.
    makefile = (ROOT / "Makefile").read_text()
    assert re.search(r"jupyter-book build \. ", makefile), "make book no longer builds the repository root"
