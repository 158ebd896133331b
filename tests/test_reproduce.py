"""A stored result is checked exactly where it was written, and by its spread elsewhere."""

import os
import subprocess
import sys

import pandas as pd
import pytest
import torch

from pgcourse import reproduce

RUN = pd.DataFrame({"step": [100, 200, 300, 400], "value": [10.0, 20.0, 30.0, 40.0]})
# every stored seed; the means over their later halves are 35 (seed 0), 22 and 42: a range of
# [22, 42], widened by its width on either side to [2, 62]
RUNS = pd.concat([RUN.assign(seed=0), RUN.assign(value=[0.0, 0.0, 22.0, 22.0], seed=1),
                  RUN.assign(value=[0.0, 0.0, 42.0, 42.0], seed=2)])


def _stored(tmp_path, fingerprint):
    csv = tmp_path / "curves.csv"
    RUNS.to_csv(csv, index=False)
    (tmp_path / "curves.csv.numerics").write_text(fingerprint + "\n")
    return csv


def _check(csv, live):
    return reproduce.check_rerun(csv, "a run", live, RUNS, 0, ["step", "value"], rerun="python script.py")


def test_the_same_numbers_match_exactly_on_any_machine(tmp_path):
    assert _check(_stored(tmp_path, "another machine"), RUN.copy()) == "exact"


def test_a_difference_on_the_machine_that_wrote_the_file_means_it_is_out_of_date(tmp_path):
    csv = _stored(tmp_path, reproduce.numerics_fingerprint())
    assert reproduce.written_here(csv)
    with pytest.raises(RuntimeError, match="curves.csv is out of date for a run: rerun python script.py"):
        _check(csv, RUN.assign(value=RUN.value * (1 + 1e-6)))


def test_elsewhere_a_run_within_the_stored_spread_passes_and_one_outside_fails(tmp_path):
    csv = _stored(tmp_path, "another machine")
    assert not reproduce.written_here(csv)
    # another path (other steps, other values) whose later half does as well as the stored seeds do
    other_path = pd.DataFrame({"step": [120, 260, 390], "value": [-50.0, 55.0, 61.0]})
    assert _check(csv, other_path) == "within the stored seeds"
    for late in ([1.0, 1.0], [63.0, 63.0]):  # just outside the widened range, below and above
        with pytest.raises(RuntimeError, match=r"outside the range of the 3 stored seeds, \[22, 42\]"):
            _check(csv, pd.DataFrame({"step": [120, 260, 390, 500], "value": [30.0, 30.0, *late]}))


def test_a_file_without_a_fingerprint_is_checked_by_its_spread(tmp_path):
    csv = tmp_path / "curves.csv"
    RUNS.to_csv(csv, index=False)
    assert not reproduce.written_here(csv)
    assert _check(csv, RUN.assign(value=RUN.value + 1)) == "within the stored seeds"


def test_a_prefix_is_compared_with_the_same_rows_of_every_seed(tmp_path):
    csv = _stored(tmp_path, "another machine")
    assert reproduce.check_prefix(csv, "a run", RUN.head(2), RUNS, 0, ["step", "value"], rerun="x",
                                  rtol=1e-8) == "exact"
    # the first two rows of the seeds have later-half means 20, 0 and 0: [0, 20] widens to [-20, 40]
    assert reproduce.check_prefix(csv, "a run", RUN.head(2).assign(value=[0.0, 39.0]), RUNS, 0,
                                  ["step", "value"], rerun="x", rtol=1e-8) == "within the stored seeds"
    with pytest.raises(RuntimeError, match="outside"):
        reproduce.check_prefix(csv, "a run", RUN.head(2).assign(value=[0.0, 41.0]), RUNS, 0,
                               ["step", "value"], rerun="x", rtol=1e-8)


def _fingerprint_in_a_new_process(**env):
    code = "from pgcourse.reproduce import numerics_fingerprint; print(numerics_fingerprint())"
    return subprocess.run([sys.executable, "-c", code], env={**os.environ, **env}, capture_output=True,
                          text=True, check=True).stdout.strip()


def test_the_fingerprint_is_the_same_in_every_process_and_for_any_thread_count():
    threads = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        here = reproduce.numerics_fingerprint()
        assert torch.get_num_threads() == 2  # left as it was
    finally:
        torch.set_num_threads(threads)
    assert here == reproduce.numerics_fingerprint() == _fingerprint_in_a_new_process()


@pytest.mark.skipif(not torch.backends.mkl.is_available(), reason="the torch build has no MKL to pin")
def test_the_fingerprint_changes_when_the_blas_rounds_differently():
    # MKL's conditional numerical reproducibility mode picks another code path for its kernels
    assert _fingerprint_in_a_new_process(MKL_CBWR="COMPATIBLE") != _fingerprint_in_a_new_process()


def test_seeds_that_agree_closely_by_chance_still_leave_a_tenth_of_the_value(tmp_path):
    csv = tmp_path / "curves.csv"
    runs = pd.concat([RUN.assign(value=100.0, seed=0), RUN.assign(value=101.0, seed=1)])

    def check(value):
        return reproduce.check_rerun(csv, "a run", RUN.assign(value=value), runs, 0, ["step", "value"], rerun="x")

    assert check(110.0) == "within the stored seeds"  # within 101 + 10.1
    with pytest.raises(RuntimeError, match="widened by 10.1 on either side"):
        check(112.0)


def test_a_forgotten_fingerprint_no_longer_vouches_for_the_file(tmp_path):
    csv = _stored(tmp_path, reproduce.numerics_fingerprint())
    assert reproduce.written_here(csv)
    reproduce.forget_numerics(csv)
    assert not reproduce.written_here(csv) and not (tmp_path / "curves.csv.numerics").exists()
    reproduce.forget_numerics(csv)  # nothing to remove: no error


def test_a_rewritten_file_keeps_a_fingerprint_only_if_every_row_was_written_here(tmp_path):
    csv = _stored(tmp_path, "written elsewhere")
    assert not reproduce.refresh_numerics(csv, kept_old_rows=True)  # old rows from elsewhere
    assert not (tmp_path / "curves.csv.numerics").exists()
    assert reproduce.refresh_numerics(csv, kept_old_rows=False) and reproduce.written_here(csv)  # all new
    assert reproduce.refresh_numerics(csv, kept_old_rows=True) and reproduce.written_here(csv)  # old rows from here
