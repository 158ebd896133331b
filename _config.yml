# Jupyter Book 1.x configuration. The book's root is the repository root; only the pages
# listed in _toc.yml are built, so solutions/, exercises/ and the rest never become pages.
title: "Policy Gradient Methods"
author: The pgcourse authors
copyright: ""
logo: ""
only_build_toc_files: true
exclude_patterns:
  - ".venv/*"
  - "node_modules/*"
  - "_build/*"
  - "solutions/*"
  - "exercises/*"
  - "tests/*"
  - "benchmarks/*"
  - "scripts/*"
  - "pgcourse/*"
  - "README.md"
  - "**.ipynb_checkpoints"
  - ".pytest_cache/*"
  - "submitted/*"
  - "autograded/*"
  - "feedback/*"
  - "grading-out/*"

# A chapter runs its code whenever its code cells or the package changed: book/_ext/
# parallel_execute.py keys jupyter-cache on both and runs the chapters that need it in parallel
# before Sphinx reads them, so the figures are always those of the current package.
execute:
  execute_notebooks: cache
  # Per cell. Generous: with two chapters running at once on a loaded machine, a cell that
  # re-runs a cached experiment has been seen to take over 300 s.
  timeout: 1200
  allow_errors: false
  stderr_output: show

parse:
  myst_enable_extensions:
    - amsmath
    - colon_fence
    - deflist
    - dollarmath

bibtex_bibfiles:
  - references.bib

# No launch buttons, repository buttons or comments: the built site needs no network service.
launch_buttons:
  notebook_interface: jupyterlab
  binderhub_url: ""
  jupyterhub_url: ""
  thebe: false
  colab_url: ""
  deepnote_url: ""

html:
  use_edit_page_button: false
  use_repository_button: false
  use_issues_button: false
  use_multitoc_numbering: true
  home_page_in_navbar: true
  comments:
    hypothesis: false
    utterances: false

sphinx:
  # book/_ext/local_mathjax.py copies MathJax into the site's _static/mathjax/ and sets
  # mathjax_path to that copy: equations render with no network (Sphinx's default loads
  # MathJax from a CDN).
  local_extensions:
    local_mathjax: book/_ext
    parallel_execute: book/_ext
    accessible_pages: book/_ext
  config:
    bibtex_reference_style: author_year
    html_show_copyright: false
    html_show_sphinx: false
    # Full tracebacks in the build log when a chapter's code fails.
    nb_execution_show_tb: true
    # Offline builds: nothing to fetch from other projects' inventories.
    intersphinx_mapping: {}
