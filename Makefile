# Every target sets up .venv first; `make book` and `make test` are all a fresh machine needs.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

export PGCOURSE_QUIET := 1

.PHONY: book pdf test exercises grade bench clean

$(STAMP): pyproject.toml constraints.txt
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -c constraints.txt -e '.[dev]'
	touch $(STAMP)

exercises: $(STAMP)
	$(BIN)/pgcourse release

# The chapters run in parallel and only when their code or the package changed
# (book/_ext/parallel_execute.py); `make clean` starts from scratch.
book: exercises
	$(BIN)/jupyter-book build . -W --keep-going -n
	@echo "The book is at $(CURDIR)/_build/html/index.html"

# The whole book as one PDF, printed by Chromium from the one-page HTML build (no LaTeX).
pdf: exercises
	$(BIN)/jupyter-book build . -W --keep-going -n --builder custom --custom-builder singlehtml
	$(BIN)/python scripts/book_pdf.py _build/singlehtml _build/pdf/pgcourse.pdf

test: $(STAMP)
	$(BIN)/python -m pytest -n 2 --dist loadgroup --durations=15

grade: $(STAMP)
	$(BIN)/pgcourse grade samples/submissions --assignment 00-intro --out grading-out
	@echo "Grades: $(CURDIR)/grading-out/grades.csv; class report: $(CURDIR)/grading-out/report.html; to send to the students: $(CURDIR)/grading-out/for-students/ (never grading-out/instructor/: it holds the hidden tests)"

bench: $(STAMP)
	$(BIN)/python -m pip install --quiet -c constraints.txt -e '.[bench]'
	$(BIN)/python benchmarks/rollout.py
	$(BIN)/python benchmarks/scores.py
	$(BIN)/python benchmarks/cartpole_solve.py vpg
	$(BIN)/python benchmarks/cartpole_solve.py a2c
	$(BIN)/python benchmarks/grading.py
	$(BIN)/python benchmarks/vs_sb3.py cartpole
	$(BIN)/python benchmarks/vs_sb3.py pendulum
	$(BIN)/python benchmarks/vs_sb3_offpolicy.py
	$(BIN)/python benchmarks/grading_under_load.py
	$(BIN)/python benchmarks/mutation.py

clean:
	rm -rf _build grading-out
