"""Late submissions: when each was handed in, how late, and the penalty in points.

nbgrader records the moment of submission in ``submitted/<student>/<assignment>/timestamp.txt``
(``nbgrader submit`` and ``collect`` write it; an LMS zip has none). Given the due date, a rule
turns the lateness into a penalty, in nbgrader's plugin shape (``late_submission_penalty(student,
score, seconds_late) -> points``):

* ``none`` and ``zero`` are nbgrader's own ``LateSubmissionPlugin`` methods (no penalty; a late
  submission scores 0);
* ``P%/day`` or ``P%/hour`` (e.g. ``10%/day``): P percent of the assignment's maximum for each
  started day (hour) late, never more than the score.

grades.csv then shows, for each student, ``timestamp`` (UTC, ISO 8601; empty without a
timestamp.txt), ``late_by`` (hours, 0 when on time), ``penalty`` (points) and ``score`` (total
minus penalty): the column the LMS exports (lms.py) send.
"""

from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

RULE = re.compile(r"^\s*(?P<percent>\d+(?:\.\d+)?)\s*%\s*/\s*(?P<unit>day|hour)\s*$")
UNITS = {"day": 86_400, "hour": 3_600}
LATE_COLUMNS = ["timestamp", "late_by", "penalty", "score"]


def parse_time(text: str) -> datetime:
    """A timestamp as nbgrader writes or reads it, as an aware UTC datetime."""
    from nbgrader.utils import parse_utc

    return parse_utc(text.strip()).replace(tzinfo=timezone.utc)  # parse_utc returns naive UTC


@dataclass
class Penalty:
    """A late-penalty rule (see the module docstring) and the assignment's maximum points."""

    rule: str = "none"
    maximum: float = 0.0

    def __post_init__(self):
        self.rule = self.rule.strip().lower()
        if self.rule not in ("none", "zero") and not RULE.match(self.rule):
            raise ValueError(f"late-penalty rule {self.rule!r}: give none, zero, or P%/day or P%/hour (e.g. 10%/day)")

    def late_submission_penalty(self, student_id: str, score: float, total_seconds_late: float) -> float:
        if total_seconds_late <= 0:
            return 0.0
        if self.rule in ("none", "zero"):
            from nbgrader.plugins import LateSubmissionPlugin

            plugin = LateSubmissionPlugin(penalty_method=self.rule)
            return float(plugin.late_submission_penalty(student_id, score, total_seconds_late) or 0.0)
        match = RULE.match(self.rule)
        units = math.ceil(total_seconds_late / UNITS[match["unit"]])
        return min(score, units * float(match["percent"]) / 100 * self.maximum)


def timestamps(submissions: Path, assignment: str) -> dict[str, datetime]:
    """student -> the time in ``SUBMISSIONS/<student>/<assignment>/timestamp.txt``, where there is one."""
    found = {}
    for path in sorted(Path(submissions).glob(f"*/{assignment}/timestamp.txt")):
        found[path.parent.parent.name] = parse_time(path.read_text())
    return found


def apply(rows: list[dict], times: dict[str, datetime], due: datetime | None, penalty: Penalty) -> list[dict]:
    """Add the columns timestamp, late_by (hours), penalty and score to the rows of grades.csv."""
    for row in rows:
        when = times.get(row["student"])
        seconds = max(0.0, (when - due).total_seconds()) if when is not None and due is not None else 0.0
        total = float(row["total"])
        points = penalty.late_submission_penalty(row["student"], total, seconds)
        row["timestamp"] = when.isoformat() if when is not None else ""
        row["late_by"] = f"{seconds / 3600:.2f}"
        row["penalty"] = f"{points:g}"
        row["score"] = f"{total - points:g}"
    return rows


def write(path: Path, rows: list[dict]) -> None:
    """Write ``rows`` (grades.csv's, with the late columns) back to ``path``, keeping its column order."""
    with open(path, newline="") as f:
        fields = next(csv.reader(f))
    fields = [c for c in fields if c not in LATE_COLUMNS]
    at = fields.index("max") + 1
    fields[at:at] = LATE_COLUMNS
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        writer.writerows(rows)
