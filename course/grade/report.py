"""What a grading produces: Gradescope's results.json, the summary, the table, scores.csv.

results.json follows Gradescope's autograder format: ``execution_time``, ``output`` with
``output_visibility``, ``visibility``, ``stdout_visibility`` and ``tests``, each test ``{name,
score, max_score, output, visibility}``. What a student may see before grades are published is
kept apart from the rest:

* the top-level ``output`` (always visible) holds the public tests' count, the notes about the
  submission, the note on changes outside the TODO regions and the failing public tests, and
  what the code printed while public tests ran; never a total, a hidden test's result or count;
* there is no top-level ``score``: Gradescope adds up the tests' scores itself;
* a last, 0-point entry ``SUMMARY_NAME``, visible ``after_published``, holds the total, the hidden
  tests' count, the grader's version, the diffs against the starter and what the code printed in
  hidden tests;
* ``extra_data`` (which Gradescope keeps but does not show) holds the grader's version
  (``course/build/version.py``), so staff can tell which release produced a result;
* every output is plain text, and says so (``output_format``, ``test_output_format`` and
  ``test_name_format`` are ``"text"``; Gradescope's default for the top level would render it as
  HTML), and the student's text in it (prints, exception messages, the diffs) is made inert
  (``inert``): no terminal escape sequence and no control character but newline and tab, so a
  print can neither hide nor forge a line.

The summary counts public (visible) and hidden tests apart and never says that every test passed
while a hidden one failed.
"""

from __future__ import annotations

import csv
import json
import os
import re
import tempfile
import traceback
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from course.grade.changes import Change

PUBLIC = "visible"
AFTER_PUBLISHED = "after_published"
SUMMARY_NAME = "Summary: total, hidden tests, your changes (shown when grades are published)"
MAX_OUTPUT_CHARS = 60_000  # of the top-level output (Gradescope shows it on the results page)
TEXT_FORMAT = {"output_format": "text", "test_output_format": "text", "test_name_format": "text"}
# Terminal escape sequences (CSI, OSC, DCS and the other string sequences, two-character ones),
# then every control character but tab and newline, the C1 controls, and the Unicode characters
# that reorder or break lines (bidirectional overrides and isolates, line and paragraph separators).
_ESCAPES = re.compile(r"\x1b\[[0-?]*[ -/]*[@-~]|\x9b[0-?]*[ -/]*[@-~]"
                      r"|[\x1b\x9d\x90\x98\x9e\x9f][\]PX^_][^\x07\x1b\x9c]*(?:\x07|\x1b\\|\x9c)?"
                      r"|\x1b[ -/]*[0-~]")
_CONTROLS = re.compile("[\x00-\x08\x0b-\x1f\x7f-\x9f\u200e\u200f\u2028\u2029\u202a-\u202e"
                       "\u2066-\u2069]")


def inert(text: str) -> str:
    """``text`` as plain text that shows what it says: escape sequences removed, a CRLF made a
    newline, and any other control character removed (a lone carriage return included, which a
    terminal would use to overwrite the line)."""
    return _CONTROLS.sub("", _ESCAPES.sub("", text.replace("\r\n", "\n")))


@dataclass
class TestResult:
    name: str
    description: str
    score: float
    max_score: float
    visibility: str
    status: str  # "passed", "failed" or "skipped"
    message: str

    @property
    def public(self) -> bool:
        return self.visibility == PUBLIC

    def output(self) -> str:
        return f"{self.description}\n{self.status.upper()}: {self.message}"


STATUSES = ("passed", "failed", "skipped")


def parse_test_output(output: str) -> tuple[str, str]:
    """(status, first line of the message) of a test's ``output`` in a results.json, as
    ``TestResult.output`` writes it; ("", "") for an output it did not write."""
    for line in output.splitlines()[1:]:
        status, colon, message = line.partition(":")
        if colon and status.lower() in STATUSES and status.isupper():
            return status.lower(), message.strip()
    return "", ""


@dataclass
class Grading:
    tests: list[TestResult] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)  # about the submission: files chosen, missing
    problem: str | None = None  # why the submission got no grade (unreadable, not UTF-8)
    diffs: dict[str, str] = field(default_factory=dict)  # file name -> diff against the starter
    # file name -> its top-level statements that differ outside the regions (None: not parsed)
    changes: dict[str, list[Change] | None] = field(default_factory=dict)
    code_output: list[str] = field(default_factory=list)  # printed while public tests ran
    hidden_code_output: list[str] = field(default_factory=list)  # printed in hidden tests
    seconds: float = 0.0
    version: dict[str, Any] = field(default_factory=dict)  # see course/build/version.py

    @property
    def score(self) -> float:
        return sum(test.score for test in self.tests)

    @property
    def max_score(self) -> float:
        return sum(test.max_score for test in self.tests)

    def counts(self, public: bool) -> tuple[int, int]:
        """(passed, graded) among the public or the hidden tests; skipped ones do not count."""
        chosen = [t for t in self.tests if t.public == public and t.status != "skipped"]
        return sum(t.status == "passed" for t in chosen), len(chosen)


def _points(x: float) -> str:
    return f"{x:g}"


def public_summary(grading: Grading) -> str:
    """What may be shown before publication: the public tests only."""
    passed, total = grading.counts(public=True)
    if not total:
        return "No public tests were graded."
    text = (f"All {total} public tests passed." if passed == total
            else f"Public tests: {passed} of {total} passed.")
    if any(not test.public for test in grading.tests):
        text += " Hidden tests and the total score are shown when grades are published."
    return text


def changes_note(grading: Grading) -> str | None:
    """The note for the student on what differs from the handout outside the TODO regions: edits
    of given code (which the grader does not run) with a warning, helpers added without one."""
    edits, helpers = [], []
    for name, changes in grading.changes.items():
        if changes is None:
            edits.append(f"- {name}: could not be compared (it is not valid Python)")
            continue
        given = [str(change) for change in changes if change.given]
        added = [str(change) for change in changes if not change.given]
        if given:
            edits.append(f"- {name}: " + "; ".join(given))
        if added:
            helpers.append(f"- {name}: " + "; ".join(added))
    parts = []
    if edits:
        parts.append("Changes outside the TODO regions: the grader runs the handout's given code "
                     "(train, td_targets, optimize_q_network, HERType, ...), so changes to it are "
                     "not graded; update_replay_buffer and run_episode are graded as you wrote "
                     "them, given lines included.\n" + "\n".join(edits))
    if helpers:
        parts.append("Helpers you added (fine: your functions may call them):\n"
                     + "\n".join(helpers))
    return "\n\n".join(parts) or None


def summary(grading: Grading) -> str:
    lines = [f"Score: {_points(grading.score)} / {_points(grading.max_score)}"]
    passed, total = grading.counts(public=True)
    if total:
        lines.append(f"All {total} public tests passed." if passed == total
                     else f"Public tests: {passed} of {total} passed.")
    passed, total = grading.counts(public=False)
    if total:
        lines.append(f"Hidden tests: {passed} of {total} passed.")
    skipped = [t.name for t in grading.tests if t.status == "skipped"]
    if skipped:
        lines.append(f"Skipped on this grader (no points either way): {', '.join(skipped)}.")
    if grading.version:
        lines.append(f"Grader version: {grading.version['version']}.")
    return "\n".join(lines)


def table(grading: Grading) -> str:
    """One line per test, for the instructor's terminal."""
    rows = []
    for test in grading.tests:
        where = "public" if test.public else "hidden"
        line = (f"{test.status.upper():7} {_points(test.score):>3}/{_points(test.max_score):<3} "
                f"{where}  {test.name}")
        if test.status == "failed":
            line += f"\n          {inert(test.message).splitlines()[0][:160]}"
        rows.append(line)
    return "\n".join(rows)


def _cut(text: str) -> str:
    if len(text) > MAX_OUTPUT_CHARS:
        return text[:MAX_OUTPUT_CHARS] + "\n... (output cut here)"
    return text


def top_level_output(grading: Grading) -> str:
    """The always-visible output: nothing in it depends on a hidden test."""
    parts = [public_summary(grading)]
    if grading.notes:
        parts.append("About your submission:\n" + "\n".join(f"- {n}" for n in grading.notes))
    note = changes_note(grading)
    if note:
        parts.append(note)
    failed = [t for t in grading.tests if t.status == "failed" and t.public]
    if failed:
        parts.append("Public tests to look at (run `python -m pytest` in the handout to debug):\n"
                     + "\n".join(f"- {t.name}: {t.message.splitlines()[0][:200]}"
                                 for t in failed))
    parts.extend(grading.code_output)
    return _cut("\n\n".join(parts))


def published_output(grading: Grading) -> str:
    """The summary entry's output, shown once grades are published."""
    parts = [summary(grading)]
    for name, diff in grading.diffs.items():
        parts.append(f"What you changed in {name} (diff against the handout):\n"
                     + (diff or "(no changes: this is the handout's starter)"))
    parts.extend(grading.hidden_code_output)
    return _cut("\n\n".join(parts))


def results_json(grading: Grading) -> dict[str, Any]:
    return {
        "execution_time": round(grading.seconds, 1),
        "extra_data": dict(grading.version),
        **TEXT_FORMAT,
        "output": inert(top_level_output(grading)),
        "output_visibility": "visible",
        "visibility": "visible",
        "stdout_visibility": "hidden",
        "tests": [
            *({"name": t.name, "score": t.score, "max_score": t.max_score,
               "output": inert(t.output()), "visibility": t.visibility}
              for t in grading.tests),
            {"name": SUMMARY_NAME, "score": 0, "max_score": 0,
             "output": inert(published_output(grading)), "visibility": AFTER_PUBLISHED},
        ],
    }


def total_score(results: dict[str, Any]) -> float:
    """The total of a results.json, as Gradescope adds it up."""
    return sum(test["score"] for test in results["tests"])


def internal_error_json(error: BaseException, seconds: float,
                        version: dict[str, Any] | None = None) -> dict[str, Any]:
    """results.json for a grader failure: visible, and clearly not the student's fault."""
    details = "".join(traceback.format_exception(type(error), error, error.__traceback__))
    return {
        "score": 0,
        "execution_time": round(seconds, 1),
        "extra_data": dict(version or {}),
        **TEXT_FORMAT,
        "output": inert("The autograder itself failed while grading this submission; this is "
                        "not a verdict on your code. Please tell the course staff.\n\n"
                        f"Grader error: {type(error).__name__}: {error}\n\n{details[-6000:]}"),
        "visibility": "visible",
        "stdout_visibility": "hidden",
        "tests": [],
    }


def write_json(results: dict[str, Any], path: Path) -> None:
    """Write atomically, so a half-written results.json is never left behind."""
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, scratch = tempfile.mkstemp(dir=path.parent, prefix=".results-", suffix=".json")
    with os.fdopen(handle, "w", encoding="utf-8") as out:
        json.dump(results, out, indent=2)
        out.write("\n")
    os.replace(scratch, path)


# student: the results folder's name; submission: the export's folder; name, email, sid: from
# Gradescope's submission_metadata.yml (group members joined with "; "); version: the grader's.
CSV_COLUMNS = ("student", "score", "max_score", "public_passed", "public_total", "hidden_passed",
               "hidden_total", "changed_given_code", "problem", "submission", "name", "email",
               "sid", "version")


# A cell starting with one of these is run as a formula by a spreadsheet (OWASP's CSV injection).
FORMULA_STARTS = ("=", "+", "-", "@", "\t", "\r")


def csv_cell(value: Any) -> Any:
    """A cell no spreadsheet runs: an int or a float as it is, anything else as text, with a
    leading ``'`` where it would start a formula (a student's name, an exception's class)."""
    if isinstance(value, int | float) and not isinstance(value, bool):
        return value
    text = "" if value is None else str(value)
    return "'" + text if text.startswith(FORMULA_STARTS) else text


def read_cell(text: str) -> str:
    """A cell of a CSV written by ``write_csv`` as it was before ``csv_cell`` quoted it."""
    return text[1:] if text.startswith("'") and text[1:].startswith(FORMULA_STARTS) else text


def write_csv(rows: Sequence[dict[str, Any]], path: Path, columns: Sequence[str]) -> None:
    """Write ``rows`` as a CSV file with the header ``columns``, every cell through ``csv_cell``
    (every CSV the tools write comes here); other keys are left out (a row kept from an older
    file may carry a column dropped since)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="", encoding="utf-8") as out:
        writer = csv.DictWriter(out, fieldnames=columns, extrasaction="ignore")
        writer.writeheader()
        writer.writerows({key: csv_cell(value) for key, value in row.items() if key in columns}
                         for row in rows)


def write_scores_csv(rows: list[dict[str, Any]], path: Path) -> None:
    write_csv(rows, path, CSV_COLUMNS)


def write_changed_csv(rows: list[dict[str, str]], path: Path) -> None:
    write_csv(rows, path, ("student", "changed_given_code"))  # OUT/changed.csv
