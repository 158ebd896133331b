"""The ``pgcourse`` command line: check, release, grade (as ``make grade`` runs it), export, train."""

import csv
import dataclasses
from pathlib import Path

import pandas as pd
import pytest

from pgcourse.cli import main
from pgcourse.grading.course import same_tree
from pgcourse.grading.samples import write_samples

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = ROOT / "tests" / "fixtures" / "grading"
SUBMISSIONS = FIXTURES / "submissions"

pytestmark = pytest.mark.xdist_group("grading")


def test_check_reports_each_test_cell(capsys):
    assert main(["check", str(SUBMISSIONS / "correct" / "tiny" / "tiny.ipynb")]) == 0
    out = capsys.readouterr().out
    assert "PASS   test_add" in out and "PASS   test_discounted" in out
    assert "2 of 2 test cells pass (3 of 3 points" in out

    assert main(["check", str(SUBMISSIONS / "name-error" / "tiny" / "tiny.ipynb")]) == 1
    out = capsys.readouterr().out
    assert "ERROR  test_add         (1 point)    NameError: name 'bb' is not defined" in out
    assert "PASS   test_discounted" in out


def test_check_explains_missing_and_broken_files(capsys, tmp_path):
    assert main(["check", str(tmp_path / "nope.ipynb")]) == 2
    assert "no such file" in capsys.readouterr().err
    assert main(["check", str(SUBMISSIONS / "not-json" / "tiny" / "tiny.ipynb")]) == 2
    assert "is not a notebook: it is not valid JSON" in capsys.readouterr().err


def test_release_writes_exercises_and_nothing_else(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["release", "tiny", "--solutions", str(FIXTURES / "solutions"), "--exercises", "ex"]) == 0
    assert sorted(p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*")) == ["ex", "ex/tiny", "ex/tiny/tiny.ipynb"]
    text = (tmp_path / "ex" / "tiny" / "tiny.ipynb").read_text()
    assert "BEGIN SOLUTION" not in text and "HIDDEN TESTS" not in text and "rewards_hidden" not in text
    first = (tmp_path / "ex" / "tiny" / "tiny.ipynb").read_bytes()
    assert main(["release", "tiny", "--solutions", str(FIXTURES / "solutions"), "--exercises", "ex"]) == 0
    assert (tmp_path / "ex" / "tiny" / "tiny.ipynb").read_bytes() == first, "a release must be byte-stable"
    assert not (ROOT / "gradebook.db").exists()


def test_samples_are_up_to_date(tmp_path):
    write_samples("00-intro", tmp_path, solutions=ROOT / "solutions")
    assert same_tree(tmp_path, ROOT / "samples" / "submissions") == [], \
        "samples/submissions is out of date: run `python -m pgcourse.grading.samples`"


def test_make_grade_on_the_samples(tmp_path, capsys):
    """What `make grade` runs: the three sample submissions of 00-intro."""
    out = tmp_path / "grading-out"
    code = main(["grade", str(ROOT / "samples" / "submissions"), "--assignment", "00-intro", "--out", str(out),
                 "--jobs", "2"])
    assert code == 0
    printed = capsys.readouterr().out
    assert "3 of 3 submissions graded in this run" in printed and "class total: 3 graded" in printed
    with open(out / "grades.csv", newline="") as f:
        rows = {r["student"]: r for r in csv.DictReader(f)}
    autograded = float(rows["correct"]["max"]) - 2  # the written answer (2 points) is graded by hand
    assert float(rows["correct"]["total"]) == autograded
    assert 0 < float(rows["partly-wrong"]["total"]) < autograded
    assert float(rows["partly-wrong"]["test_reward_to_go"]) == 0
    assert float(rows["empty"]["total"]) == 0
    assert rows["correct"]["manual_pending"] == "written_why_stochastic"
    assert sorted(p.name for p in (out / "feedback").iterdir()) == ["correct.html", "empty.html", "partly-wrong.html"]

    assert main(["export", "--assignment", "00-intro", "--out", str(out)]) == 0
    assert "wrote 3 rows" in capsys.readouterr().out


def test_grade_explains_a_missing_folder(tmp_path, capsys):
    assert main(["grade", str(tmp_path / "nothing"), "--assignment", "tiny", "--out", str(tmp_path / "out"),
                 "--solutions", str(FIXTURES / "solutions")]) == 2
    assert "no such folder or zip file" in capsys.readouterr().err


def test_train_writes_history_and_learning_curve(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["train", "reinforce", "--env", "CartPole-v1", "--steps", "3000", "--seed", "1",
                 "--out", str(out), "--no-progress"]) == 0
    history = pd.read_csv(out / "history.csv")
    assert {"step", "mean_return", "wall_time"} <= set(history.columns)
    assert history["step"].iloc[-1] >= 3000
    assert (out / "learning_curve.png").stat().st_size > 10_000
    assert "wrote" in capsys.readouterr().out


def test_train_evaluates_every_steps_and_stops_at_the_return(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["train", "reinforce", "--env", "CartPole-v1", "--steps", "3000", "--seed", "1",
                 "--eval-every", "1000", "--out", str(out), "--no-progress"]) == 0
    history = pd.read_csv(out / "history.csv")
    evals = history.dropna(subset=["eval_return"])
    assert len(evals) == 3 and evals["step"].iloc[0] >= 1000  # at 1000, 2000 and 3000 steps
    assert "last evaluation" in capsys.readouterr().out
    # the first evaluation reaches any return below 9, the shortest CartPole episode: stop there
    assert main(["train", "reinforce", "--env", "CartPole-v1", "--steps", "3000", "--seed", "1",
                 "--eval-every", "1000", "--stop-return", "5", "--out", str(out), "--no-progress"]) == 0
    history = pd.read_csv(out / "history.csv")
    assert history["eval_return"].notna().sum() == 1 and history["eval_return"].notna().iloc[-1]


def test_train_ppo_on_pendulum_picks_the_pendulum_defaults(tmp_path, monkeypatch):
    from pgcourse.algos import ppo

    used = []
    train = ppo.train
    monkeypatch.setattr(ppo, "train", lambda env, config, seed: used.append(config) or train(env, config, seed))
    assert main(["train", "ppo", "--env", "Pendulum-v1", "--steps", "1", "--eval-every", "2048",
                 "--out", str(tmp_path / "run"), "--no-progress"]) == 0
    (config,) = used
    assert config == dataclasses.replace(ppo.default_config("Pendulum-v1"), total_steps=1,
                                         eval_every_steps=2048, progress=False)
    assert config.gamma == 0.9 != ppo.Config().gamma
    history = pd.read_csv(tmp_path / "run" / "history.csv")
    assert history["step"].tolist() == [2048] and history["eval_return"].notna().all()


def test_train_rejects_an_unknown_algorithm():
    with pytest.raises(ValueError, match="unknown algorithm 'nope'"):
        main(["train", "nope", "--env", "CartPole-v1"])
