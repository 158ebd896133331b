"""A correct submission keeps its points when every core is busy.

The fixture assignment ``tests/fixtures/grading/solutions/slow`` has one test cell that takes
a few seconds of CPU on an idle machine. Graded with a 1 s default cell limit while two busy
processes load both cores, it only passes because its limit comes from the reference run of
the instructor notebook on the same loaded machine (pgcourse/grading/timing.py).
"""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from pgcourse.grading.classbook import ClassBook
from pgcourse.grading.grade import Limits, grade

FIXTURES = Path(__file__).resolve().parent / "fixtures" / "grading"
SOLUTIONS = FIXTURES / "solutions"

pytestmark = pytest.mark.xdist_group("grading")


@pytest.fixture
def busy_cores():
    """Two processes that spin until the test ends (killed by their own pids)."""
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
    try:
        yield hogs
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait()


def test_a_loaded_machine_costs_no_points(tmp_path, busy_cores):
    for student in ("ann", "bob"):
        folder = tmp_path / "submissions" / student / "slow"
        folder.mkdir(parents=True)
        shutil.copy(SOLUTIONS / "slow" / "slow.ipynb", folder / "slow.ipynb")
    printed = []
    rows = grade(tmp_path / "submissions", "slow", tmp_path / "out", solutions=SOLUTIONS, jobs=2,
                 limits=Limits(cell_timeout=1, submission_timeout=300), echo=printed.append)
    assert all(hog.poll() is None for hog in busy_cores), "the busy processes should run throughout"
    for row in rows:
        assert (row["test_count_primes"], row["status"]) == ("2", "graded"), (row, printed[0])
    reference = ClassBook(tmp_path / "out" / "instructor", "slow").reference
    assert reference["copies"] == 2 and not reference["problems"]
    # the cell's limit is four times its time in the reference run, above the 1 s default
    assert reference["limits"]["test_count_primes"] == pytest.approx(4 * reference["times"]["test_count_primes"], abs=0.1)
    assert reference["limits"]["test_count_primes"] > 1
    assert "test_count_primes" in printed[0].split("time limits:")[1].splitlines()[0]
