"""LMS exports and late penalties, read back with each format's documented columns.

Canvas's gradebook CSV: Student, ID, SIS User ID, SIS Login ID, Section, one column per
assignment, and a second row "Points Possible". Moodle's grade import CSV: an identifier column
(ID number or Email address) and one column per grade item.
"""

import csv
from datetime import datetime, timezone

import pytest

from pgcourse.grading import late, lms

GRADES = [  # as grades.csv has them (all strings)
    {"student": "alice", "test_a": "3", "total": "8", "max": "10", "status": "graded", "reason": "", "manual_pending": ""},
    {"student": "bob", "test_a": "1", "total": "6.5", "max": "10", "status": "graded", "reason": "", "manual_pending": ""},
    {"student": "carol", "test_a": "0", "total": "0.5", "max": "10", "status": "flagged", "reason": "x", "manual_pending": ""},
    {"student": "dan", "test_a": "0", "total": "0", "max": "10", "status": "failed", "reason": "no notebook", "manual_pending": ""},
    {"student": "stranger", "test_a": "3", "total": "9", "max": "10", "status": "graded", "reason": "", "manual_pending": ""},
]
ROSTER = [  # erin never submitted; stranger is not enrolled
    {"student": "alice", "name": "Liddell, Alice", "lms_id": "101", "sis_user_id": "S1", "sis_login_id": "alice1",
     "section": "A", "id_number": "9001", "email": "alice@example.edu"},
    {"student": "bob", "name": "Builder, Bob", "lms_id": "102", "sis_user_id": "S2", "sis_login_id": "bob2",
     "section": "A", "id_number": "9002", "email": "bob@example.edu"},
    {"student": "carol", "name": "Danvers, Carol", "lms_id": "103", "sis_user_id": "S3", "sis_login_id": "carol3",
     "section": "B", "id_number": "9003", "email": "carol@example.edu"},
    {"student": "dan", "name": "Brown, Dan", "lms_id": "104", "sis_user_id": "S4", "sis_login_id": "dan4",
     "section": "B", "id_number": "9004", "email": "dan@example.edu"},
    {"student": "erin", "name": "Brockovich, Erin", "lms_id": "105", "sis_user_id": "S5", "sis_login_id": "erin5",
     "section": "B", "id_number": "9005", "email": "erin@example.edu"},
]
DUE = "2026-12-15 23:59:00 UTC"
# nbgrader's timestamp.txt format; bob is 25 h late (2 started days), carol 30 min, alice on time
STAMPS = {"alice": "2026-12-15 20:00:00.000000 UTC", "bob": "2026-12-17 00:59:00.000000 UTC",
          "carol": "2026-12-16 00:29:00.000000 UTC"}


@pytest.fixture
def roster_file(tmp_path):
    path = tmp_path / "roster.csv"
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=lms.ROSTER_COLUMNS)
        writer.writeheader()
        writer.writerows(ROSTER)
    return path


@pytest.fixture
def submissions(tmp_path):
    root = tmp_path / "submitted"
    for student, stamp in STAMPS.items():
        folder = root / student / "00-intro"
        folder.mkdir(parents=True)
        (folder / "timestamp.txt").write_text(stamp + "\n")
    (root / "dan" / "00-intro").mkdir(parents=True)  # no timestamp.txt
    return root


def with_penalties(submissions, rule="10%/day"):
    rows = [dict(r) for r in GRADES]
    times = late.timestamps(submissions, "00-intro")
    return late.apply(rows, times, late.parse_time(DUE), late.Penalty(rule, 10.0))


def test_timestamps_lateness_and_penalties(submissions):
    times = late.timestamps(submissions, "00-intro")
    assert times["bob"] == datetime(2026, 12, 17, 0, 59, tzinfo=timezone.utc) and "dan" not in times
    rows = {r["student"]: r for r in with_penalties(submissions)}
    assert rows["alice"]["late_by"] == "0.00" and rows["alice"]["penalty"] == "0"
    assert rows["bob"]["late_by"] == "25.00" and rows["bob"]["penalty"] == "2" and rows["bob"]["score"] == "4.5"
    # 30 minutes late is one started day: 1 point, but never more than the score (0.5)
    assert rows["carol"]["late_by"] == "0.50" and rows["carol"]["penalty"] == "0.5" and rows["carol"]["score"] == "0"
    assert rows["dan"]["timestamp"] == "" and rows["dan"]["penalty"] == "0"
    assert rows["bob"]["timestamp"] == "2026-12-17T00:59:00+00:00"


def test_penalty_rules():
    assert late.Penalty("5%/hour", 20).late_submission_penalty("s", 15, 3 * 3600 + 1) == pytest.approx(4.0)
    assert late.Penalty("zero", 20).late_submission_penalty("s", 15, 1) == 15  # nbgrader's "zero" method
    assert late.Penalty("none", 20).late_submission_penalty("s", 15, 10 ** 6) == 0
    assert late.Penalty("10%/day", 20).late_submission_penalty("s", 15, 0) == 0
    with pytest.raises(ValueError, match="late-penalty rule"):
        late.Penalty("10 per day", 20)


def test_grades_csv_gets_the_late_columns_after_max(tmp_path, submissions):
    path = tmp_path / "grades.csv"
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(GRADES[0]))
        writer.writeheader()
        writer.writerows(GRADES)
    late.write(path, with_penalties(submissions))
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        rows = {r["student"]: r for r in reader}
        assert reader.fieldnames == ["student", "test_a", "total", "max", "timestamp", "late_by", "penalty", "score",
                                     "status", "reason", "manual_pending"]
    assert rows["bob"]["penalty"] == "2" and rows["bob"]["total"] == "6.5"


def read_canvas(path):
    with open(path, newline="") as f:
        lines = list(csv.reader(f))
    header, points, body = lines[0], lines[1], lines[2:]
    return header, points, [dict(zip(header, line)) for line in body]


def expected_scores(rows):
    return {r["student"]: float(r["total"]) - float(r["penalty"]) for r in rows}


def test_canvas_export(tmp_path, roster_file, submissions):
    rows = with_penalties(submissions)
    out = tmp_path / "canvas.csv"
    done = lms.export(rows, lms.read_roster(roster_file), "canvas", out, "00-intro (4711)")
    header, points, body = read_canvas(out)
    assert header == ["Student", "ID", "SIS User ID", "SIS Login ID", "Section", "00-intro (4711)"]
    assert points[0].strip() == "Points Possible" and points[-1] == "10"
    ids = [line["ID"] for line in body]
    assert sorted(ids) == ["101", "102", "103", "104", "105"]  # every roster student, once
    folder = {p["lms_id"]: p["student"] for p in ROSTER}
    want = expected_scores(rows)
    for line in body:
        student = folder[line["ID"]]
        if student == "erin":
            assert line["00-intro (4711)"] == "0"  # no submission: an explicit 0 by default
        else:
            assert float(line["00-intro (4711)"]) == pytest.approx(want[student]), student
    assert body[0]["Student"] == "Liddell, Alice" and body[0]["SIS Login ID"] == "alice1" and body[0]["Section"] == "A"
    assert done.missing == ["erin"] and done.not_in_roster == ["stranger"] and done.failed == ["dan"]


def test_moodle_export_and_empty_cells(tmp_path, roster_file, submissions):
    rows = with_penalties(submissions)
    out = tmp_path / "moodle.csv"
    done = lms.export(rows, lms.read_roster(roster_file), "moodle", out, "00-intro", missing="empty")
    with open(out, newline="") as f:
        reader = csv.DictReader(f)
        body = list(reader)
        assert reader.fieldnames == ["ID number", "Email address", "00-intro"]
    assert sorted(line["ID number"] for line in body) == ["9001", "9002", "9003", "9004", "9005"]
    folder = {p["id_number"]: p["student"] for p in ROSTER}
    want = expected_scores(rows)
    for line in body:
        student = folder[line["ID number"]]
        assert line["Email address"] == f"{student}@example.edu"
        if student == "erin":
            assert line["00-intro"] == ""
        else:
            assert float(line["00-intro"]) == pytest.approx(want[student]), student
    assert done.not_in_roster == ["stranger"]


def test_plain_csv_export_without_penalties(tmp_path, roster_file):
    out = tmp_path / "plain.csv"
    lms.export([dict(r) for r in GRADES], lms.read_roster(roster_file), "csv", out, "00-intro")
    with open(out, newline="") as f:
        body = {line["student"]: line for line in csv.DictReader(f)}
    assert sorted(body) == ["alice", "bob", "carol", "dan", "erin"]
    assert body["bob"]["score"] == "6.5" and body["bob"]["penalty"] == "0" and body["erin"]["status"] == "missing"


def test_roster_problems_are_errors(tmp_path, roster_file):
    roster = lms.read_roster(roster_file)
    roster[1]["id_number"] = roster[1]["email"] = ""
    with pytest.raises(ValueError, match="bob"):
        lms.export(GRADES, roster, "moodle", tmp_path / "m.csv", "00-intro")
    twice = tmp_path / "twice.csv"
    twice.write_text("student,lms_id\nalice,1\nalice,2\n")
    with pytest.raises(ValueError, match="twice"):
        lms.read_roster(twice)
    (tmp_path / "bad.csv").write_text("folder,lms_id\nalice,1\n")
    with pytest.raises(ValueError, match="'student' column"):
        lms.read_roster(tmp_path / "bad.csv")
