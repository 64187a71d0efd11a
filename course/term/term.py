"""A term's grading: who each submission of a Gradescope export is, and what staff read afterwards.

    python -m course.grade --batch EXPORT --release dist/release/autograder.zip [--out dist/grades]
    python -m course.grade --batch EXPORT [--out dist/grades] [--regrade NAME ...]
    python -m course.term dist/grades        # rebuild tests.csv and the table; grades nothing

Gradescope's "Export Submissions" gives a folder with ``submission_metadata.yml`` and one folder
per submission (``submission_123456/``). The YAML maps each folder to its details, with Ruby-symbol
keys (``:submitters:``, each with ``:name:``, ``:sid:``, ``:email:``); a group submission has
several submitters. A folder the YAML does not name, or a folder without the YAML (a plain folder
of zips), is named by its folder as before.

What a batch leaves in OUT, besides ``<student>/results.json`` and ``scores.csv`` (one row per
submission):

* ``students.csv``: one row per student for an LMS, each member of a group with the group's score;
* ``tests.csv`` and a Markdown table: per graded test, how many students failed it (and how many
  of those left its TODO unfinished) and skipped it; the printed table ranks tests by the students
  who failed them in code they wrote, gives tests failed by exactly the same students one row, and
  counts unfinished TODOs in one line per part, so one student cannot fill it; rebuilt from the
  results.json of the students in ``OUT/scores.csv`` alone by ``python -m course.term OUT``;
* ``diffs/<student>/``: the submitted ``trainer.py`` and ``run_episode.py`` as graded, each with a
  ``.diff`` against the handout's starter, and the starters in ``diffs/_starter/``, for a
  similarity tool that takes the starter as base code (see ``course/STAFF.md``).

Every row carries the grader's version (``course/build/version.py``). ``--release`` grades with a
released autograder (its own code, points and ``version.json``) instead of this checkout; a
regrade that would leave rows of two versions in one scores.csv is refused unless
``--allow-mixed-versions`` is given, and then says which rows differ.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import zipfile
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from course.build.version import VERSION_FILE, grader_version
from course.grade import report
from course.grade.changes import unified_diff
from course.grade.messages import NOT_IMPLEMENTED
from course.sandbox.scratch import remove_tree, temporary_folder

METADATA_FILE = "submission_metadata.yml"
SCORES_CSV = "scores.csv"
TESTS_CSV = "tests.csv"
DIFFS = "diffs"
STARTER_FOLDER = "_starter"
CHANGED_CSV = "changed.csv"
SIMILARITY_REPORT = "similarity.md"  # and similarity.csv beside it (course/term/similarity.py)
TOP_MESSAGES = 3
MAX_MESSAGE_CHARS = 300  # of a failure message's first line, in tests.csv
TABLE_MESSAGE_CHARS = 110  # in the printed table
MAX_TABLE_ROWS = 15  # printed; tests.csv has them all
TABLE_TESTS_NAMED = 4  # in a row's cell; more are counted
MAX_LABEL_CHARS = 80
TESTS_COLUMNS = ("test", "visibility", "points", "students", "failed", "not_implemented",
                 "skipped", "passed",
                 *(f"{what}_{i}" for i in range(1, TOP_MESSAGES + 1)
                   for what in ("message", "count")))


class TermError(ValueError):
    """A problem with the export or the command (one line, for the staff member who ran it)."""


# --- who each submission is -----------------------------------------------------------------------

@dataclass
class Entry:
    """One submission of the folder, and who submitted it."""

    student: str  # readable and unique in the folder: the name of its results and diffs folders
    submission: str  # the folder's (or zip's) name in the export
    path: Path
    names: list[str] = field(default_factory=list)
    emails: list[str] = field(default_factory=list)
    sids: list[str] = field(default_factory=list)
    # each submitter whole (name, email, sid), for one row per student in students.csv
    people: list[dict[str, str]] = field(default_factory=list)

    def identity(self) -> dict[str, str]:
        """The scores.csv columns that say who this is; group members joined with '; '."""
        return {"student": self.student, "submission": self.submission,
                "name": "; ".join(self.names), "email": "; ".join(self.emails),
                "sid": "; ".join(self.sids)}

    def matches(self, wanted: str) -> bool:
        """Whether ``wanted`` (any case) is this entry's student, folder, email, name or sid."""
        keys = {self.student, self.submission, self.path.stem, *self.emails, *self.names,
                *self.sids}
        return wanted.strip().casefold() in {key.casefold() for key in keys if key}


def _plain_keys(value: Any) -> Any:
    """Ruby's symbol keys (``:name``) as plain ones (``name``), at every depth."""
    if isinstance(value, dict):
        return {str(key).lstrip(":"): _plain_keys(item) for key, item in value.items()}
    if isinstance(value, list):
        return [_plain_keys(item) for item in value]
    return value


def _text(value: Any) -> str:
    return "" if value is None else str(value).strip()


def read_metadata(folder: Path) -> dict[str, list[dict[str, str]]]:
    """Submission folder -> its submitters (``name``, ``email``, ``sid``) from the export's
    ``submission_metadata.yml``; empty when there is none. Raises ``TermError`` for a file that
    is not valid YAML or not shaped like an export's."""
    path = folder / METADATA_FILE
    if not path.is_file():
        return {}
    try:
        import yaml  # only a Gradescope export needs it; grading one submission does not
    except ImportError as error:
        raise TermError(f"reading {path} needs PyYAML: pip install -r course/requirements.txt") \
            from error
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as error:
        raise TermError(f"{path}: not UTF-8 text ({error.reason})") from error
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None) or getattr(error, "context_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
        problem = getattr(error, "problem", None) or str(error).splitlines()[0]
        raise TermError(f"{path}: not valid YAML ({where}{problem})") from error
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise TermError(f"{path}: expected a mapping of submission folders to their details, "
                        f"found a {type(data).__name__}")
    found = {}
    for key, details in data.items():
        details = _plain_keys(details)
        submitters = details.get("submitters") if isinstance(details, dict) else None
        if not isinstance(submitters, list) or \
                not all(isinstance(person, dict) for person in submitters):
            raise TermError(f"{path}: {key}: expected a mapping with a list of submitters, each "
                            "with :name:, :sid: and :email:")
        found[str(key)] = [{"name": _text(person.get("name")), "email": _text(person.get("email")),
                            "sid": _text(person.get("sid"))} for person in submitters]
    return found


def _label(names: list[str]) -> str:
    """A readable folder name for the submitters: letters and digits kept, the rest '_'."""
    parts = []
    for name in names:
        cleaned = "".join(c if c.isalnum() or c == "-" else "_" for c in name)
        cleaned = "_".join(piece for piece in cleaned.split("_") if piece)
        if cleaned:
            parts.append(cleaned)
    return "+".join(parts)[:MAX_LABEL_CHARS]


def _reserved_names() -> tuple[str, ...]:
    """The names the batch's output uses beside the students' folders (OUT/) or among them
    (OUT/diffs/): no submission may take one."""
    return (DIFFS, STARTER_FOLDER, SCORES_CSV, STUDENTS_CSV, TESTS_CSV, CHANGED_CSV,
            SIMILARITY_REPORT, Path(SIMILARITY_REPORT).with_suffix(".csv").name)


def _submissions(folder: Path) -> list[Path]:
    return sorted(entry for entry in folder.iterdir()
                  if not entry.name.startswith((".", "__"))
                  and (entry.is_dir() or entry.suffix.lower() == ".zip"))


def entries_in(folder: Path) -> list[Entry]:
    """Every subfolder and zip of ``folder`` (a Gradescope export or any folder of
    submissions), named from ``submission_metadata.yml`` where it names them."""
    metadata = read_metadata(folder)
    taken = {DIFFS}  # the diffs folder sits beside the students' folders
    reserved = {name.casefold() for name in _reserved_names()}
    found = []
    for path in _submissions(folder):
        people = metadata.get(path.name, [])
        if metadata and not people:
            print(f"note: {path.name} is not in {METADATA_FILE}; named by its folder",
                  file=sys.stderr)
        student = _label([person["name"] for person in people]) or \
            (path.stem if path.is_file() else path.name)
        if student.casefold() in reserved:  # a submission named _starter, scores.csv, ...
            renamed = f"{student}-submission"
            print(f"note: {path.name} is named {renamed}: {student} is a name the batch's own "
                  "output uses", file=sys.stderr)
            student = renamed
        if student in taken:  # two "Ada Lovelace"s, or both "alice/" and "alice.zip"
            student = path.name if path.name not in taken else f"{student}_{path.name}"
        taken.add(student)
        found.append(Entry(student, path.name, path,
                           names=[p["name"] for p in people if p["name"]],
                           emails=[p["email"] for p in people if p["email"]],
                           sids=[p["sid"] for p in people if p["sid"]], people=people))
    return found


def select(entries: list[Entry], wanted: Sequence[str]) -> list[Entry]:
    """The entries that ``--regrade`` names; each name must pick exactly one submission."""
    chosen: list[Entry] = []
    for name in wanted:
        matching = [entry for entry in entries if entry.matches(name)]
        if not matching:
            raise TermError(f"--regrade {name!r} matches no submission (give a student, a "
                            "submission folder or an email)")
        if len(matching) > 1:
            raise TermError(f"--regrade {name!r} matches {len(matching)} submissions ("
                            + ", ".join(e.submission for e in matching)
                            + "); name one by its submission folder")
        if matching[0] not in chosen:
            chosen.append(matching[0])
    return chosen


# --- scores.csv across regrades -------------------------------------------------------------------

def read_scores(path: Path) -> list[dict[str, str]]:
    """The rows of an existing scores.csv; none when there is no such file."""
    if not path.is_file():
        return []
    with path.open(newline="", encoding="utf-8") as source:
        return [{key: report.read_cell(value) if isinstance(value, str) else value
                 for key, value in row.items()} for row in csv.DictReader(source)]


def merge_rows(old: list[dict[str, Any]], new: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """``old`` with each of the ``new`` rows in place of the row of the same submission folder
    (or, for a scores.csv of before that column, the same student); others are appended."""
    rows = list(old)
    for row in new:
        at = next((i for i, r in enumerate(rows) if r.get("submission") == row["submission"]),
                  None)
        if at is None:
            at = next((i for i, r in enumerate(rows) if r.get("student") == row["student"]), None)
        if at is None:
            rows.append(row)
        else:
            rows[at] = row
    return rows


# --- one grader version per scores.csv ------------------------------------------------------------

MAX_NAMED = 5  # students named per version in a warning


def versions_of(rows: Sequence[dict[str, Any]]) -> dict[str, list[str]]:
    """Grader version -> the students of the rows that carry it, in the rows' order."""
    found: dict[str, list[str]] = {}
    for row in rows:
        found.setdefault(str(row.get("version") or "(none)"), []).append(str(row.get("student")))
    return found


def _named(students: list[str]) -> str:
    shown = ", ".join(students[:MAX_NAMED])
    more = len(students) - MAX_NAMED
    rows = "row" if len(students) == 1 else "rows"
    return f"{len(students)} {rows} ({shown}{f' and {more} more' if more > 0 else ''})"


def version_report(rows: Sequence[dict[str, Any]]) -> tuple[bool, str]:
    """(whether every row carries one version, a line that says which, or a warning naming the
    rows of each version)."""
    found = versions_of(rows)
    if not found:
        return True, f"{SCORES_CSV} has no rows"
    if len(found) == 1:
        label = next(iter(found))
        return True, f"every row of {SCORES_CSV} ({len(rows)}) carries grader version {label}"
    # The version of fewer rows first: those are the ones a head TA looks for.
    parts = [f"{label} in {_named(students)}"
             for label, students in sorted(found.items(), key=lambda item: len(item[1]))]
    return False, (f"WARNING: {SCORES_CSV} mixes {len(found)} grader versions, so its rows were "
                   "not all graded alike: " + "; ".join(parts))


def announce_versions(rows: Sequence[dict[str, Any]]) -> bool:
    """Print whether every row carries one version (a warning on stderr when not); returns
    whether it does."""
    one, line = version_report(rows)
    print(line, file=sys.stdout if one else sys.stderr, flush=True)
    return one


def refuse_mixed_versions(old: list[dict[str, Any]], regraded: list[Entry], current: str,
                          scores: Path) -> None:
    """Raise ``TermError`` if regrading ``regraded`` with the grader ``current`` would leave a
    scores.csv of more than one version (checked before anything is graded)."""
    planned = merge_rows(old, [{**entry.identity(), "version": current} for entry in regraded])
    others = {label: students for label, students in versions_of(planned).items()
              if label != current}
    if others:
        count = sum(len(students) for students in others.values())
        raise TermError(f"{scores}: {count} row(s) that this regrade leaves were graded by "
                        f"{', '.join(others)}, not by this grader ({current}); regrade everyone "
                        "with one release (--batch --release, course/STAFF.md) or pass "
                        "--allow-mixed-versions")


# --- one row per student, for an LMS --------------------------------------------------------------

STUDENTS_CSV = "students.csv"
STUDENTS_COLUMNS = ("sid", "name", "email", "score", "max_score", "submission", "student",
                    "group_size", "version", "problem")


def student_rows(entries: Sequence[Entry], rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per student of each scores.csv row: a group's row once for each submitter, with
    the group's score. A submission the metadata does not name (or that is no longer in the
    export) gives one row with the identity that scores.csv has."""
    by_submission = {entry.submission: entry for entry in entries}
    found = []
    for row in rows:
        entry = by_submission.get(str(row.get("submission")))
        people = entry.people if entry and entry.people else \
            [{key: str(row.get(key) or "") for key in ("name", "email", "sid")}]
        for person in people:
            found.append({**{key: row.get(key, "") for key in STUDENTS_COLUMNS}, **person,
                          "group_size": len(people)})
    return found


def student_warnings(rows: Sequence[dict[str, Any]]) -> list[str]:
    """What would go wrong in an LMS import: a student on two rows, or a row with no sid and no
    email to match."""
    warnings = []
    seen: dict[str, str] = {}
    for row in rows:
        key = (row.get("sid") or row.get("email") or "").casefold()
        if not key:
            warnings.append(f"{STUDENTS_CSV}: {row['student']} has no sid or email (its folder "
                            f"is not in {METADATA_FILE}); match it by hand")
        elif key in seen:
            warnings.append(f"{STUDENTS_CSV}: {row.get('sid') or row.get('email')} is on two "
                            f"rows ({seen[key]} and {row['submission']}); keep one")
        else:
            seen[key] = str(row.get("submission"))
    return warnings


def write_students_csv(rows: Sequence[dict[str, Any]], path: Path) -> None:
    report.write_csv(rows, path, STUDENTS_COLUMNS)


# --- grading with a released autograder -----------------------------------------------------------

def unpack_release(release: Path, scratch: Path) -> Path:
    """The root of the released autograder ``release`` (its zip, unpacked into ``scratch``, or
    an unpacked one). Raises ``TermError`` for anything that is not a stamped autograder."""
    if not release.exists():
        raise TermError(f"--release {release}: no such file or folder")
    if release.is_dir():
        root = release
    elif zipfile.is_zipfile(release):
        with zipfile.ZipFile(release) as archive:
            archive.extractall(scratch)
        root = scratch
    else:
        raise TermError(f"--release {release}: not an autograder zip nor an unpacked one")
    # course/grade.py in the releases made before course/ had folders, course/grade/ since
    if not any((root / "course" / name).is_file() for name in ("grade.py", "grade/__main__.py")):
        raise TermError(f"--release {release}: holds no course/grade/, so it is no autograder")
    if not (root / VERSION_FILE).is_file():
        raise TermError(f"--release {release}: no {VERSION_FILE}, so its rows could not say "
                        "which release graded them; build it with python -m course.release")
    stamp = grader_version(root)
    if "problem" in stamp:
        raise TermError(f"--release {release}: {VERSION_FILE}: {stamp['problem']}")
    return root


def grade_with_release(release: Path, argv: list[str]) -> tuple[int, str]:
    """Run ``python -m course.grade ARGV`` from the released autograder, so its own code, points
    file and version grade; returns (its exit status, the release's version)."""
    with temporary_folder(prefix="release-") as scratch:
        root = unpack_release(release, scratch)
        label = grader_version(root)["version"]
        print(f"grading with release {label} ({release})", flush=True)
        done = subprocess.run([sys.executable, "-m", "course.grade", *argv], cwd=root,
                              env={**os.environ, "PYTHONPATH": str(root)}, check=False)
    return done.returncode, label


def release_report(rows: Sequence[dict[str, Any]], label: str) -> tuple[bool, str]:
    """(whether every row carries the release's version ``label``, a line that says so or
    names the rows that do not)."""
    if not rows:
        return False, f"WARNING: {SCORES_CSV} has no rows"
    one, line = version_report(rows)
    if one and rows[0].get("version") == label:
        return True, f"every row of {SCORES_CSV} ({len(rows)}) carries release {label}"
    return False, line if not one else \
        f"WARNING: the rows of {SCORES_CSV} carry {rows[0].get('version')}, not release {label}"


# --- the files for a similarity check -------------------------------------------------------------

def write_starters(diffs: Path, starters: dict[str, str]) -> None:
    """The handout's starters in ``diffs/_starter/``: the base code of the similarity check."""
    folder = diffs / STARTER_FOLDER
    folder.mkdir(parents=True, exist_ok=True)
    for name, text in starters.items():
        (folder / name).write_text(text, encoding="utf-8")


def write_diffs(folder: Path, files: dict[str, bytes], starters: dict[str, str]) -> None:
    """The submitted files as graded, each with its ``.diff`` against the starter, in
    ``folder`` (replaced, so a regrade leaves nothing of an older submission)."""
    remove_tree(folder)
    if not files:
        return
    folder.mkdir(parents=True)
    for name, data in files.items():
        (folder / name).write_bytes(data)
        (folder / f"{name}.diff").write_text(unified_diff(starters[name], data, name),
                                             encoding="utf-8")


# --- which tests the term failed ------------------------------------------------------------------

@dataclass
class FailureTally:
    """How one graded test went across the term."""

    test: str
    visibility: str
    points: float = 0.0
    students: int = 0
    failed: int = 0
    not_implemented: int = 0  # of the failed: the TODO was left unfinished
    skipped: int = 0
    # first lines of the other failures' messages
    messages: Counter[str] = field(default_factory=Counter)
    # who: student -> first line, for the failures in code they wrote; the unfinished; skipped
    failed_by: dict[str, str] = field(default_factory=dict)
    unfinished_by: set[str] = field(default_factory=set)
    skipped_by: set[str] = field(default_factory=set)

    @property
    def passed(self) -> int:
        return self.students - self.failed - self.skipped

    @property
    def part(self) -> str:
        """The part of the assignment the test belongs to: its name up to the first dot."""
        return self.test.split(".", 1)[0]


def read_results(out: Path) -> dict[str, dict[str, Any]]:
    """Student -> their results.json: the students of ``out/scores.csv`` (so results left from
    an older batch do not count), or every ``out/<student>/results.json`` without one."""
    listed = [row["student"] for row in read_scores(out / SCORES_CSV) if row.get("student")]
    paths = [out / student / "results.json" for student in listed] if listed else \
        sorted(out.glob("*/results.json"))
    found = {}
    for path in paths:
        try:
            found[path.parent.name] = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
            raise TermError(f"{path}: not a readable results.json ({error})") from error
    return found


def tally_tests(results: dict[str, dict[str, Any]]) -> list[FailureTally]:
    """Per graded test (the summary entry left out), how many students failed and skipped it,
    most-failed first (then most-skipped, then in the report's order)."""
    by_test: dict[str, FailureTally] = {}
    for student, student_results in results.items():
        for test in student_results.get("tests", []):
            if test.get("name") == report.SUMMARY_NAME:
                continue
            row = by_test.setdefault(
                test["name"], FailureTally(test["name"], test.get("visibility", "")))
            status, message = report.parse_test_output(test.get("output", ""))
            row.students += 1
            row.points = max(row.points, float(test.get("max_score") or 0))
            if status == "failed":
                row.failed += 1
                # a TODO left as in the handout: counted apart, so the commonest messages show
                # what went wrong in the code that was written
                if message.startswith(NOT_IMPLEMENTED):
                    row.not_implemented += 1
                    row.unfinished_by.add(student)
                else:
                    row.messages[message[:MAX_MESSAGE_CHARS]] += 1
                    row.failed_by[student] = message[:MAX_MESSAGE_CHARS]
            elif status == "skipped":
                row.skipped += 1
                row.skipped_by.add(student)
    order = {name: i for i, name in enumerate(by_test)}
    return sorted(by_test.values(), key=lambda r: (-r.failed, -r.skipped, order[r.test]))


def write_tests_csv(rows: list[FailureTally], path: Path) -> None:
    lines = []
    for row in rows:
        line: dict[str, Any] = {"test": row.test, "visibility": row.visibility,
                                "points": f"{row.points:g}", "students": row.students,
                                "failed": row.failed, "not_implemented": row.not_implemented,
                                "skipped": row.skipped, "passed": row.passed}
        for i, (message, count) in enumerate(row.messages.most_common(TOP_MESSAGES), 1):
            line[f"message_{i}"], line[f"count_{i}"] = message, count
        lines.append(line)
    report.write_csv(lines, path, TESTS_COLUMNS)


@dataclass
class TableRow:
    """One row of the printed table: the tests that exactly the same students failed (in code
    they wrote) and skipped. A student who fails many tests alone so fills one row, not many."""

    tests: list[FailureTally]
    failed_by: frozenset[str]
    skipped_by: frozenset[str]

    @property
    def students(self) -> int:
        return max(test.students for test in self.tests)

    def messages(self) -> Counter[str]:
        """First line -> how many of the row's students failed with it (each counted once)."""
        # a dict, not a set: ties keep the order met, as in tests.csv
        pairs = dict.fromkeys((message, student) for test in self.tests
                              for student, message in test.failed_by.items())
        return Counter(message for message, _ in pairs)


def table_rows(tallies: list[FailureTally]) -> list[TableRow]:
    """The tests someone failed in code they wrote or skipped, one row per set of students,
    the most students first (then the most who skipped, then in ``tallies``' order)."""
    rows: dict[tuple[frozenset[str], frozenset[str]], TableRow] = {}
    for tally in tallies:
        key = (frozenset(tally.failed_by), frozenset(tally.skipped_by))
        if any(key):
            rows.setdefault(key, TableRow([], *key)).tests.append(tally)
    order = {key: i for i, key in enumerate(rows)}
    return sorted(rows.values(), key=lambda row: (-len(row.failed_by), -len(row.skipped_by),
                                                  order[(row.failed_by, row.skipped_by)]))


def unfinished_parts(tallies: list[FailureTally]) -> dict[str, set[str]]:
    """Part -> the students who left a TODO of it unfinished, the most students first."""
    found: dict[str, set[str]] = {}
    for tally in tallies:
        if tally.unfinished_by:
            found.setdefault(tally.part, set()).update(tally.unfinished_by)
    return dict(sorted(found.items(), key=lambda item: (-len(item[1]), item[0])))


def _cell(text: str) -> str:
    text = text if len(text) <= TABLE_MESSAGE_CHARS else text[:TABLE_MESSAGE_CHARS - 3] + "..."
    return text.replace("|", "\\|").replace("`", "'")


def _tests_cell(tests: list[FailureTally]) -> str:
    names = [test.test + ("" if test.visibility == report.PUBLIC else " (hidden)")
             for test in tests]
    if len(names) > TABLE_TESTS_NAMED:
        names = [*names[:TABLE_TESTS_NAMED - 1],
                 f"and {len(names) - TABLE_TESTS_NAMED + 1} more"]
    return ", ".join(names)


def _students(count: int) -> str:
    return f"{count} student" + ("" if count == 1 else "s")


def markdown_table(rows: list[FailureTally], students: int, without_tests: int = 0) -> str:
    """The tests someone failed in code they wrote or skipped (see ``table_rows``, at most
    ``MAX_TABLE_ROWS`` rows) as a Markdown table, with a line on the unfinished TODOs and one on
    the rest."""
    lines = [f"{students} results; "
             f"{sum(1 for r in rows if not (r.failed or r.skipped))} of {len(rows)} graded tests "
             "passed for everyone."]
    if without_tests:
        lines.append(f"{without_tests} results.json hold no tests (the grader failed on them); "
                     "they are not counted below.")
    shown = table_rows(rows)
    if shown:
        lines += ["", "Failed in code the students wrote (TODOs left unfinished are not counted "
                  "here); tests failed and skipped by exactly the same students share a row.", "",
                  "| tests | students failed | skipped | commonest failures (students) |",
                  "|---|---:|---:|---|"]
        for row in shown[:MAX_TABLE_ROWS]:
            messages = "; ".join(f"{count}x `{_cell(message)}`"
                                 for message, count in row.messages().most_common(TOP_MESSAGES))
            lines.append(f"| {_tests_cell(row.tests)} | {len(row.failed_by)} of {row.students} "
                         f"| {len(row.skipped_by)} | {messages} |")
    if len(shown) > MAX_TABLE_ROWS:
        lines.append(f"\n... and {len(shown) - MAX_TABLE_ROWS} more rows of tests that someone "
                     f"failed or skipped: see {TESTS_CSV}.")
    unfinished = unfinished_parts(rows)
    if unfinished:
        lines.append(f"\nLeft unfinished ('{NOT_IMPLEMENTED}'): " + "; ".join(
            f"{part} by {_students(len(who))}" for part, who in unfinished.items()) + ".")
    return "\n".join(lines)


def summarize(out: Path) -> str:
    """Write ``out/tests.csv`` from ``out/*/results.json`` and return the Markdown table."""
    results = read_results(out)
    rows = tally_tests(results)
    write_tests_csv(rows, out / TESTS_CSV)
    without_tests = sum(1 for r in results.values() if not r.get("tests"))
    return markdown_table(rows, len(results), without_tests)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m course.term",
        description="Rebuild OUT/tests.csv and print the per-test failure table from the "
                    "results.json of the students in OUT/scores.csv, without grading anything, "
                    "and say whether every row of scores.csv carries one grader version.")
    parser.add_argument("out", type=Path, help="the batch's output folder (e.g. dist/grades)")
    args = parser.parse_args(argv)
    if not args.out.is_dir():
        print(f"python -m course.term: error: {args.out} is not a folder", file=sys.stderr)
        return 1
    try:
        table = summarize(args.out)
    except TermError as problem:
        print(f"python -m course.term: error: {problem}", file=sys.stderr)
        return 1
    print(table)
    print(f"wrote {args.out / TESTS_CSV}")
    rows = read_scores(args.out / SCORES_CSV)
    if rows:  # results.json without a scores.csv say nothing of versions here
        announce_versions(rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
