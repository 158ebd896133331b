"""The ``pgcourse`` command line: check, release, grade (as ``make grade`` runs it), export, train."""

import csv
import dataclasses
import shutil
from pathlib import Path

import nbformat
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
    assert "PASS     test_add         1 / 1" in out and "PASS     test_discounted  2 / 2" in out
    assert "2 of 2 test cells pass: 3 of 3 points from the visible tests" in out

    assert main(["check", str(SUBMISSIONS / "name-error" / "tiny" / "tiny.ipynb")]) == 1
    out = capsys.readouterr().out
    assert "ERROR    test_add         0 / 1     NameError: name 'bb' is not defined" in out
    assert "PASS     test_discounted  2 / 2" in out


def test_check_gives_the_graders_points_for_a_warning(capsys):
    """The test passes, but the cell wrote a warning to stderr: nbgrader gives it 0, and so does check."""
    assert main(["check", str(SUBMISSIONS / "warns" / "tiny" / "tiny.ipynb")]) == 1
    out = capsys.readouterr().out
    assert "FAIL     test_add         0 / 1     wrote to stderr (a test cell that does scores 0): " in out
    assert "UserWarning: add is deprecated" in out


def test_check_shows_progress_what_tests_printed_and_timeouts(capsys, tmp_path):
    from pgcourse.grading.check import check, format_results

    nb = nbformat.read(SUBMISSIONS / "correct" / "tiny" / "tiny.ipynb", as_version=4)
    test_add = next(c for c in nb.cells if c.metadata.get("nbgrader", {}).get("grade_id") == "test_add")
    test_add.source = 'print(f"return reached: {add(100, 23.4)}")\n' + test_add.source
    discounted = next(c for c in nb.cells if c.metadata.get("nbgrader", {}).get("grade_id") == "discounted")
    discounted.source = "def discounted(rewards, gamma):\n    while True:\n        pass"
    nbformat.write(nb, tmp_path / "tiny.ipynb")
    results = check(tmp_path / "tiny.ipynb", timeout=10, progress=True)
    bar = capsys.readouterr().err
    assert "test_discounted" in bar and "cell" in bar, "a progress bar naming the cell being run"
    text = format_results(results)
    assert "PASS     test_add         1 / 1\n" in text and "| return reached: 123.4" in text
    assert ("TIMEOUT  test_discounted  0 / 2     TimeoutError: This cell took longer than the 10 s limit "
            "(it was stopped after 10.") in text
    assert "KeyboardInterrupt" not in text and "CellTimeoutError" not in text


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
    """What `make grade` runs: the three sample submissions of 00-intro; check agrees with it."""
    from pgcourse.grading.check import check

    out = tmp_path / "grading-out"
    code = main(["grade", str(ROOT / "samples" / "submissions"), "--assignment", "00-intro", "--out", str(out),
                 "--jobs", "2"])
    assert code == 0
    printed = capsys.readouterr().out
    assert "3 of 3 submissions graded in this run" in printed and "class total: 3 graded" in printed
    assert "totals (autograded points;" in printed and f"class report: {out / 'report.html'}" in printed
    assert f"send to the students: {out / 'for-students'}/" in printed
    with open(out / "grades.csv", newline="") as f:
        rows = {r["student"]: r for r in csv.DictReader(f)}
    autograded = float(rows["correct"]["max"]) - 2  # the written answer (2 points) is graded by hand
    assert float(rows["correct"]["total"]) == autograded
    assert 0 < float(rows["partly-wrong"]["total"]) < autograded
    assert float(rows["partly-wrong"]["test_reward_to_go"]) == 0
    assert float(rows["empty"]["total"]) == 0
    assert rows["correct"]["manual_pending"] == "written_why_stochastic"
    assert sorted(p.name for p in (out / "for-students").iterdir()) == ["correct.html", "empty.html", "mathjax",
                                                                        "partly-wrong.html"]
    assert "data:image/png;base64," in (out / "report.html").read_text()
    for student, row in rows.items():
        results = check(ROOT / "samples" / "submissions" / student / "00-intro" / "00-intro.ipynb", progress=False)
        assert {r.grade_id: r.score for r in results} == \
            {name: float(row[name]) for name in row if name.startswith("test_")}, student

    assert main(["export", "--assignment", "00-intro", "--out", str(out)]) == 0
    assert "wrote 3 rows" in capsys.readouterr().out

    # the Canvas file, with a late penalty: partly-wrong handed in 25 h late (2 started days, 20%
    # of the maximum), correct on time; "absent" is enrolled and has no submission, "empty" is
    # not in the roster
    submitted = tmp_path / "submitted"
    shutil.copytree(ROOT / "samples" / "submissions", submitted)
    (submitted / "correct" / "00-intro" / "timestamp.txt").write_text("2026-12-15 20:00:00.000000 UTC\n")
    (submitted / "partly-wrong" / "00-intro" / "timestamp.txt").write_text("2026-12-17 00:59:00.000000 UTC\n")
    roster = tmp_path / "roster.csv"
    roster.write_text("student,name,lms_id,sis_user_id,sis_login_id,section\n"
                      "correct,\"Doe, Jane\",101,S1,jdoe,A\npartly-wrong,\"Roe, Rick\",102,S2,rroe,A\n"
                      "absent,\"Poe, Pat\",103,S3,ppoe,B\n")
    assert main(["export", "--assignment", "00-intro", "--out", str(out), "--format", "canvas", "--roster", str(roster),
                 "--column", "00-intro (4711)", "--submissions", str(submitted),
                 "--due", "2026-12-15 23:59:00 UTC", "--late-penalty", "10%/day"]) == 0
    printed = capsys.readouterr().out
    assert "late penalties (10%/day, due 2026-12-15 23:59:00 UTC): 1 students: partly-wrong" in printed
    assert "no submission (0): absent" in printed and "in no roster row, so not in 00-intro-canvas.csv: empty" in printed
    with open(out / "grades.csv", newline="") as f:
        rows = {r["student"]: r for r in csv.DictReader(f)}
    maximum = float(rows["correct"]["max"])
    assert rows["partly-wrong"]["late_by"] == "25.00" and float(rows["partly-wrong"]["penalty"]) == pytest.approx(0.2 * maximum)
    assert rows["correct"]["penalty"] == "0" and rows["correct"]["timestamp"] == "2026-12-15T20:00:00+00:00"
    with open(out / "00-intro-canvas.csv", newline="") as f:
        lines = list(csv.reader(f))
    assert lines[0] == ["Student", "ID", "SIS User ID", "SIS Login ID", "Section", "00-intro (4711)"]
    assert lines[1][0].strip() == "Points Possible" and float(lines[1][-1]) == maximum
    canvas = {line[1]: line for line in lines[2:]}
    assert sorted(canvas) == ["101", "102", "103"]
    assert float(canvas["101"][-1]) == float(rows["correct"]["total"])
    assert float(canvas["102"][-1]) == pytest.approx(float(rows["partly-wrong"]["total"]) - 0.2 * maximum)
    assert canvas["103"][-1] == "0" and canvas["101"][0] == "Doe, Jane"


def one_line_error(capsys, argv, expected):
    """Run ``argv``: exit status 2 and one line on stderr that contains ``expected``."""
    with_exit = None
    try:
        code = main(argv)
    except SystemExit as e:  # argparse's own errors
        code = with_exit = e.code
    err = capsys.readouterr().err
    assert code == 2, (argv, code, err)
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert expected in err, err
    return err, with_exit


def test_grade_explains_a_missing_folder(tmp_path, capsys):
    one_line_error(capsys, ["grade", str(tmp_path / "nothing"), "--assignment", "tiny", "--out", str(tmp_path / "out"),
                            "--solutions", str(FIXTURES / "solutions")], "no such folder or zip file")


def test_grade_names_the_assignments_and_leaves_no_output_folder(tmp_path, capsys):
    one_line_error(capsys, ["grade", str(SUBMISSIONS), "--assignment", "tinyy", "--out", str(tmp_path / "out"),
                            "--solutions", str(FIXTURES / "solutions")],
                   "unknown assignment 'tinyy'; the assignments in")
    assert not (tmp_path / "out").exists()
    err, _ = one_line_error(capsys, ["release", "nope", "--solutions", str(FIXTURES / "solutions"),
                                     "--exercises", str(tmp_path / "ex")], "unknown assignment 'nope'")
    assert "slow, tiny" in err and not (tmp_path / "ex").exists()


def test_grade_outside_the_repository_asks_for_solutions(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    one_line_error(capsys, ["grade", str(SUBMISSIONS), "--assignment", "tiny", "--out", "out"],
                   "run this in the course repository, or pass --solutions PATH")
    assert not (tmp_path / "out").exists()


def test_export_of_nothing_is_one_line(tmp_path, capsys):
    one_line_error(capsys, ["export", "--assignment", "tiny", "--out", str(tmp_path)], "no graded class for tiny")


def test_train_mistakes_are_one_line(capsys):
    err, _ = one_line_error(capsys, ["train", "nope", "--env", "CartPole-v1"], "unknown algorithm 'nope'")
    assert "known algorithms: reinforce, vpg, a2c" in err
    one_line_error(capsys, ["train", "reinforce", "--env", "CartPol-v1", "--steps", "100"],
                   "unknown environment 'CartPol-v1': Environment `CartPol` doesn't exist. Did you mean: `CartPole`?")
    _, exited = one_line_error(capsys, ["train", "reinforce", "--steps", "-5"],
                               "argument --steps: must be a positive number, got -5")
    assert exited == 2
    one_line_error(capsys, ["grade", "x", "--assignment", "tiny", "--out", "o", "--jobs", "0"],
                   "argument --jobs: must be a positive number, got 0")


def test_help_lists_algorithms_and_defaults_without_markup(capsys):
    import re

    texts = {}
    for command in ("train", "grade", "check", "release", "export", None):
        with pytest.raises(SystemExit):
            main([command, "--help"] if command else ["--help"])
        texts[command] = capsys.readouterr().out
    train = " ".join(texts["train"].split())
    assert "reinforce, vpg, a2c" in train and "(default: runs/latest)" in train
    assert "Defaults of the algorithms: reinforce: 100000 steps" in train
    for command, text in texts.items():
        assert "``" not in text and "::" not in text and not re.search(r":(func|class|mod):", text), command
        assert "(default: None)" not in text, command
    # every option of grade says what it does
    from pgcourse.cli import parser

    (subcommands,) = [a for a in parser()._actions if a.dest == "command"]
    grade_options = [a for a in subcommands.choices["grade"]._actions if a.option_strings]
    assert len(grade_options) >= 12
    assert all(a.help and len(a.help) > 10 for a in grade_options), [a.dest for a in grade_options if not a.help]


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

