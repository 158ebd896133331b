"""Every cached result the book plots is what its script computes today, for one seed.

The chapters check the same thing when they are executed (Chapter 1, 3, 4 and 6); these tests
catch a stale file without building the book. Each script's ``check`` re-runs seed 0 and raises
if the stored rows differ; the last tests make sure a tampered file is caught.
"""

import pathlib
import sys

import pandas as pd
import pytest

from pgcourse.reproduce import record_numerics

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "benchmarks"))

import dps_curves  # noqa: E402
import gae_sweep  # noqa: E402
import learning_curves  # noqa: E402
import overestimation  # noqa: E402
import reinforce_estimators  # noqa: E402
import reinforce_vs_vpg  # noqa: E402


def test_dps_curves_is_what_the_script_gives():
    dps_curves.check(seed=0)


def test_reinforce_estimators_is_what_the_script_gives():
    table = reinforce_estimators.check(seed=0)
    assert list(table.index) == list(reinforce_estimators.METHODS)


def test_reinforce_vs_vpg_is_what_the_script_gives():
    table = reinforce_vs_vpg.check(seed=0)
    assert list(table.index) == list(reinforce_vs_vpg.METHODS)


def test_gae_sweep_is_what_the_script_gives():
    cells = [(0.99, lam) for lam in gae_sweep.LAMS]
    assert len(gae_sweep.check(cells, seed=0)) == len(cells)


def test_gae_sweep_covers_the_grid_the_script_defines():
    sweep = pd.read_csv(gae_sweep.OUT)
    assert sorted(sweep["gamma"].unique()) == sorted(gae_sweep.GAMMAS)
    assert sorted(sweep["lam"].unique()) == sorted(gae_sweep.LAMS)
    assert sweep.groupby(["gamma", "lam"]).size().eq(gae_sweep.SEEDS).all()
    assert (sweep["total_steps"] == gae_sweep.STEPS).all()


def test_a_changed_learning_curve_is_caught(tmp_path):
    stored = pd.read_csv(reinforce_estimators.OUT)
    first = stored.index[(stored["seed"] == 0)][3]
    stored.loc[first, "mean_return"] += 1.0
    tampered = tmp_path / "reinforce_estimators.csv"
    stored.to_csv(tampered, index=False)
    record_numerics(tampered)  # written here: only an exact match will do
    methods = {stored.loc[first, "method"]: reinforce_estimators.METHODS[stored.loc[first, "method"]]}
    with pytest.raises(RuntimeError, match="out of date"):
        learning_curves.check(methods, tampered, reinforce_estimators.STEPS, seed=0)


def test_a_changed_sweep_cell_is_caught(tmp_path):
    stored = pd.read_csv(gae_sweep.OUT)
    cell = (stored["gamma"] == 0.99) & (stored["lam"] == 0.0) & (stored["seed"] == 0)
    stored.loc[cell, "final_return"] *= 1.001
    tampered = tmp_path / "gae_sweep.csv"
    stored.to_csv(tampered, index=False)
    record_numerics(tampered)  # written here: only an exact match will do
    with pytest.raises(RuntimeError, match="out of date"):
        gae_sweep.check([(0.99, 0.0)], seed=0, csv=tampered)


def test_a_changed_overestimation_row_is_caught(tmp_path):
    """Chapter 10's check re-runs the first 2,000 steps of a method; a changed stored value of the
    critic's estimate at the stored action, in the second row, must fail it."""
    stored = pd.read_csv(overestimation.OUT)
    row = stored.index[(stored["method"] == "DDPG") & (stored["seed"] == 0) & (stored["step"] == 2_000)]
    stored.loc[row, "q_estimate_stored"] += 0.01  # a change of 3e-4 of the value
    tampered = tmp_path / "overestimation.csv"
    stored.to_csv(tampered, index=False)
    record_numerics(tampered)  # written here: only an exact match will do
    with pytest.raises(RuntimeError, match="out of date"):
        overestimation.check(stored, "DDPG", seed=0, total_steps=2_000, csv=tampered)
