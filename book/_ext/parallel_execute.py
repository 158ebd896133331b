"""Execute the chapters in parallel, and only those whose code or package changed.

myst-nb's ``cache`` execution mode (``execute_notebooks: cache`` in ``_config.yml``) runs a
chapter only when ``jupyter-cache`` holds no executed copy of it, and it runs the chapters one
after another while Sphinx reads them. This extension does the running first, in parallel:
when the build starts it looks up every chapter in the cache, executes the ones missing from
it in a pool of processes (one kernel each, the longest first), and stores the results, so
that when Sphinx reads the chapters myst-nb finds all of them in the cache.

What an entry is keyed on:

* jupyter-cache's own hash of the chapter: its code cells, their metadata and the kernel. A
  change of prose alone re-executes nothing; a changed code cell re-executes that chapter.
* The package the code calls: the cache lives in a folder named after a hash of the files of
  ``pgcourse/``, of ``book/data/`` (the results some chapters load), ``pyproject.toml`` and
  ``constraints.txt``. Any change there starts an empty cache (and the stale ones are removed),
  so that no figure is ever that of an older package.

The cache is ``_build/.jupyter_cache/<key>/`` under the book's root whatever the output
directory (``make book`` and ``tests/test_book.py`` share it), or the folder named by the
environment variable ``PGCOURSE_BOOK_CACHE``. ``PGCOURSE_BOOK_JOBS`` sets the number of
chapters run at once (default: the number of CPUs). A fresh clone (as in CI) has no cache and
executes everything.

A chapter that fails here is not stored: myst-nb then executes it again while reading it and
reports the failing cell as a build warning, with its traceback.
"""

from __future__ import annotations

import concurrent.futures
import hashlib
import os
import shutil
import time
from pathlib import Path

from sphinx.util import logging

LOGGER = logging.getLogger(__name__)

#: Paths (relative to the book's root) whose content keys the cache: what the chapters run.
KEYED_ON = ("pgcourse", "book/data", "pyproject.toml", "constraints.txt")
#: jupyter-cache's reader of MyST notebooks, registered by myst-nb.
MYST_READER = {"name": "myst_nb_md", "type": "plugin"}


def package_key(root):
    """A short hash of every file the chapters' results depend on besides their own code."""
    digest = hashlib.sha256()
    for name in KEYED_ON:
        path = Path(root) / name
        files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
        for file in files:
            if "__pycache__" in file.parts or not file.exists():
                continue
            digest.update(str(file.relative_to(root)).encode() + b"\0" + file.read_bytes() + b"\0")
    return digest.hexdigest()[:16]


def set_cache_path(app, config):
    """Point myst-nb at the cache of the current package (before myst-nb reads its config)."""
    root = Path(app.srcdir)
    chosen = os.environ.get("PGCOURSE_BOOK_CACHE")
    if chosen:
        path = Path(chosen)
    else:
        parent = root / "_build" / ".jupyter_cache"
        path = parent / package_key(root)
        if parent.is_dir():  # caches of older packages can never match again
            for stale in parent.iterdir():
                if stale != path and stale.is_dir():
                    shutil.rmtree(stale, ignore_errors=True)
    path.mkdir(parents=True, exist_ok=True)
    config.nb_execution_cache_path = str(path)


def _execute(path, timeout, allow_errors):
    """Run one chapter in a fresh kernel in its own folder; (notebook, seconds, traceback)."""
    from jupyter_cache.executors.utils import single_nb_execution
    from myst_nb.core.read import myst_nb_reader_plugin

    notebook = myst_nb_reader_plugin(path)
    result = single_nb_execution(notebook, cwd=str(Path(path).parent), timeout=timeout,
                                 allow_errors=allow_errors)
    # The exception itself may not pickle back to the parent process; its text does.
    return result.nb, result.time, result.exc_string if result.err is not None else None


def _is_notebook(path):
    """A MyST notebook: a markdown page with a kernel in its front matter (as jupytext writes)."""
    if path.suffix != ".md":
        return False
    head = path.read_text(encoding="utf-8")[:2000]
    return head.startswith("---") and "kernelspec:" in head


def _previous_seconds(cache, uri):
    """How long the last run of this chapter took (to start the longest first), or None."""
    times = [r.data.get("execution_seconds") for r in cache.list_cache_records()
             if r.uri == uri and r.data.get("execution_seconds") is not None]
    return times[-1] if times else None


def execute_missing(app, env, docnames):
    """Before Sphinx reads the pages: execute, in parallel, the chapters not in the cache."""
    config = app.config
    if config.nb_execution_mode != "cache":
        return
    from jupyter_cache import get_cache
    from jupyter_cache.base import CacheBundleIn
    from myst_nb.core.read import myst_nb_reader_plugin

    cache = get_cache(config.nb_execution_cache_path)
    missing = []
    for docname in docnames:
        path = Path(env.doc2path(docname))
        if not _is_notebook(path):
            continue
        try:
            cache.match_cache_notebook(myst_nb_reader_plugin(str(path)))
        except KeyError:
            missing.append(str(path))
    if not missing:
        return
    # Longest first (by the last run, else by size), so that no long chapter starts last.
    missing.sort(key=lambda p: (_previous_seconds(cache, p) or 0, Path(p).stat().st_size), reverse=True)
    jobs = int(os.environ.get("PGCOURSE_BOOK_JOBS", os.cpu_count() or 1))
    LOGGER.info(f"parallel_execute: executing {len(missing)} chapter(s), {jobs} at a time")
    start = time.perf_counter()
    with concurrent.futures.ProcessPoolExecutor(max_workers=jobs) as pool:
        futures = {pool.submit(_execute, p, config.nb_execution_timeout,
                               config.nb_execution_allow_errors): p for p in missing}
        for future in concurrent.futures.as_completed(futures):
            path = futures[future]
            notebook, seconds, error = future.result()
            name = Path(path).relative_to(app.srcdir)
            if error is not None:
                last = error.strip().splitlines()[-1] if error.strip() else "no message"
                LOGGER.info(f"parallel_execute: {name} failed ({last}); myst-nb will run it "
                            "again and report it")
                continue
            cache.add_nb_to_project(path, read_data=MYST_READER)
            cache.cache_notebook_bundle(
                CacheBundleIn(notebook, path, data={"execution_seconds": seconds}),
                check_validity=False, overwrite=True)
            LOGGER.info(f"parallel_execute: {name} executed in {seconds:.0f} s")
    LOGGER.info(f"parallel_execute: done in {time.perf_counter() - start:.0f} s")


def setup(app):
    # Before myst-nb's own config-inited handler (priority 500) turns the config into its own.
    app.connect("config-inited", set_cache_path, priority=400)
    app.connect("env-before-read-docs", execute_missing)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
