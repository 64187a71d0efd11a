"""Course tooling: a term's grading. A Gradescope export's names reach scores.csv, a broken
export stops with one line, the per-test failure table counts and orders failures, the diffs for
a similarity check are written, a regrade changes only its own rows, and every result says which
grader version produced it."""

import csv
import json
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from course.build import make_autograder, version
from course.grade import grade, report
from course.term import batch, term
from course.tests.test_grader import reference_files, starter_files, write_submission

# A staff tool's package, from course/requirements.txt (CI installs it; a checkout with only
# requirements.txt skips these tests and says why).
pytest.importorskip("yaml", reason="staff tools need pip install -r course/requirements.txt")

REPO = Path(__file__).resolve().parents[2]
ONLY = ["final.copies"]  # one small group: these tests are about the batch, not the grading
METADATA = """\
submission_101:
  :submitters:
  - :name: Ada Lovelace
    :sid: '20260001'
    :email: ada@example.edu
  :created_at: 2026-11-30 23:10:02.123456000 -08:00
  :score: 61.0
submission_102:
  :submitters:
  - :name: Charles Babbage
    :sid: '20260002'
    :email: charles@example.edu
  - name: Grace Hopper
    sid: 20260003
    email: grace@example.edu
  :created_at: 2026-12-01 08:00:00.000000000 -08:00
  :score: 0.0
"""


def make_export(folder: Path) -> Path:
    """A Gradescope-style export: Ada (the reference), a group (the starter) and a folder the
    YAML does not name (the reference)."""
    write_submission(folder / "submission_101", reference_files())
    write_submission(folder / "submission_102", starter_files())
    write_submission(folder / "submission_103", reference_files())
    (folder / term.METADATA_FILE).write_text(METADATA)
    return folder


def scores(out: Path) -> list[dict[str, str]]:
    with (out / "scores.csv").open(newline="") as source:
        return list(csv.DictReader(source))


def short_commit() -> str:
    return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, check=True,
                          capture_output=True, text=True).stdout.strip()


@pytest.fixture(scope="module")
def graded_export(tmp_path_factory):
    """The export, graded once on ONLY: (export folder, output folder)."""
    folder = tmp_path_factory.mktemp("term")
    export = make_export(folder / "export")
    out = folder / "grades"
    batch.grade_batch(export, out, only=ONLY, jobs=1)
    return export, out


@pytest.mark.slow  # grades submissions
def test_metadata_names_reach_scores_csv(graded_export):
    _, out = graded_export
    rows = {row["submission"]: row for row in scores(out)}
    assert set(rows) == {"submission_101", "submission_102", "submission_103"}
    ada, group, unnamed = rows["submission_101"], rows["submission_102"], rows["submission_103"]
    assert (ada["student"], ada["name"], ada["email"], ada["sid"]) == \
        ("Ada_Lovelace", "Ada Lovelace", "ada@example.edu", "20260001")
    assert group["name"] == "Charles Babbage; Grace Hopper"
    assert group["email"] == "charles@example.edu; grace@example.edu"
    assert group["sid"] == "20260002; 20260003"
    assert (unnamed["student"], unnamed["name"]) == ("submission_103", "")
    assert (ada["score"], group["score"], unnamed["score"]) == ("2.0", "0.0", "2.0")
    assert json.loads((out / "Ada_Lovelace" / "results.json").read_text())["tests"]


def test_keys_with_or_without_the_leading_colon_are_read(tmp_path):
    (tmp_path / term.METADATA_FILE).write_text(METADATA)
    people = term.read_metadata(tmp_path)
    assert people["submission_102"][1] == {"name": "Grace Hopper", "email": "grace@example.edu",
                                           "sid": "20260003"}
    assert term.read_metadata(tmp_path / "no export here") == {}


@pytest.mark.parametrize("text", [
    "submission_101:\n  :submitters: [\n",  # not YAML
    "- submission_101\n- submission_102\n",  # YAML, but a list
    "submission_101:\n  :submitters: Ada Lovelace\n",  # submitters not a list of people
])
def test_a_malformed_metadata_file_gives_a_one_line_error(tmp_path, capsys, text):
    export = tmp_path / "export"
    write_submission(export / "submission_101", reference_files())
    (export / term.METADATA_FILE).write_text(text)
    assert grade.main([str(export), "--batch", "--out", str(tmp_path / "out")]) == 1
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and "Traceback" not in error
    assert error.startswith("python -m course.grade: error: ") and term.METADATA_FILE in error
    assert not (tmp_path / "out").exists()  # nothing was graded


def fake_results(out: Path, student: str, outcomes: dict[str, tuple[str, str]]) -> None:
    """A results.json as the grader writes it; outcomes: test -> (status, message)."""
    grading = report.Grading(tests=[
        report.TestResult(name, f"what {name} tests", 0.0 if status != "passed" else 1.0,
                          0.0 if status == "skipped" else 1.0,
                          "visible" if name.startswith("public") else "after_published",
                          status, message)
        for name, (status, message) in outcomes.items()])
    report.write_json(report.results_json(grading), out / student / "results.json")


@pytest.fixture
def term_results(tmp_path):
    """Six students' fake results: public.b is failed by all (one left it unfinished), hidden.a
    by two; public.c is skipped once; public.d passes for everyone."""
    out = tmp_path / "grades"
    passed = ("passed", "fine")
    public_b = ["not implemented yet: x", "wrong reward", "wrong reward", "timed out", "exited",
                "crashed"]
    hidden_a = ["wrong goal\ndetails", "wrong goal\nother details"]
    for i, message in enumerate(public_b):
        fake_results(out, f"s{i + 1}", {
            "hidden.a": ("failed", hidden_a[i]) if i < len(hidden_a) else passed,
            "public.b": ("failed", message),
            "public.c": ("skipped", "no MuJoCo") if i == 0 else passed,
            "public.d": passed})
    return out


def test_the_failure_table_counts_and_orders_failures(term_results):
    rows = term.tally_tests(term.read_results(term_results))
    assert [(r.test, r.failed, r.not_implemented, r.skipped, r.passed) for r in rows] == [
        ("public.b", 6, 1, 0, 0), ("hidden.a", 2, 0, 0, 4), ("public.c", 0, 0, 1, 5),
        ("public.d", 0, 0, 0, 6)]
    # The commonest first lines, the unfinished TODO counted apart; ties in the order met.
    assert rows[0].messages.most_common(3) == [("wrong reward", 2), ("timed out", 1),
                                              ("exited", 1)]
    assert rows[1].messages.most_common() == [("wrong goal", 2)]  # first lines only
    table = term.markdown_table(rows, 6)
    lines = [line for line in table.splitlines() if line.startswith("| ")]
    # public.b: five failed in code they wrote; the sixth left it unfinished (its own line).
    assert lines[1] == ("| public.b | 5 of 6 | 0 | 2x `wrong reward`; 1x `timed out`; "
                        "1x `exited` |")
    assert lines[2].startswith("| hidden.a (hidden) | 2 of 6 | 0 | 2x `wrong goal` |")
    assert lines[3].startswith("| public.c | 0 of 6 | 1 |")
    assert len(lines) == 4 and "public.d" not in table  # passed for everyone: one line says so
    assert "1 of 4 graded tests passed for everyone" in table
    assert "Left unfinished ('not implemented yet'): public by 1 student." in table


def test_the_printed_table_stays_short(term_results, monkeypatch):
    monkeypatch.setattr(term, "MAX_TABLE_ROWS", 1)
    table = term.markdown_table(term.tally_tests(term.read_results(term_results)), 6)
    assert "| public.b |" in table and "| hidden.a" not in table
    assert "... and 2 more rows of tests that someone failed or skipped: see tests.csv." in table


def messy_term(out: Path) -> None:
    """Twenty students: s0 left all of ``random`` unfinished and failed six ``future`` tests
    alone in code of their own; s1 and s2 both failed ``final.goal``; the rest pass."""
    random = [f"random.t{i}" for i in range(11)]
    future = [f"future.t{i}" for i in range(6)]
    passed = ("passed", "fine")
    for i in range(20):
        outcomes = {name: passed for name in [*random, *future, "final.goal"]}
        if i == 0:
            outcomes.update({name: ("failed", "not implemented yet: random") for name in random})
            outcomes.update({name: ("failed", "IndexError: out of range") for name in future})
        if i in (1, 2):
            outcomes["final.goal"] = ("failed", "the goal is not the last state")
        fake_results(out, f"s{i}", outcomes)


def test_one_student_cannot_fill_the_failure_table(tmp_path):
    messy_term(tmp_path)
    table = term.markdown_table(term.tally_tests(term.read_results(tmp_path)), 20)
    rows = [line for line in table.splitlines() if line.startswith("| ") and "---" not in line]
    # A header, the test two students failed first, then s0's six failures in one row; the
    # unfinished random makes no row at all.
    assert len(rows) == 3
    assert rows[1].startswith("| final.goal (hidden) | 2 of 20 | 0 | 2x `the goal is not")
    assert rows[2].startswith("| future.t0 (hidden), future.t1 (hidden), future.t2 (hidden), "
                              "and 3 more | 1 of 20 | 0 | 1x `IndexError: out of range` |")
    assert "random.t" not in table
    assert "Left unfinished ('not implemented yet'): random by 1 student." in table


def test_tests_failed_by_different_students_keep_rows_of_their_own(tmp_path):
    fake_results(tmp_path, "s1", {"public.a": ("failed", "wrong"), "public.b": ("failed", "bad")})
    fake_results(tmp_path, "s2", {"public.a": ("passed", "fine"), "public.b": ("failed", "bad")})
    rows = term.table_rows(term.tally_tests(term.read_results(tmp_path)))
    assert [[t.test for t in row.tests] for row in rows] == [["public.b"], ["public.a"]]
    assert rows[0].messages() == {"bad": 2}


def test_tests_csv_is_rebuilt_from_results_without_grading(term_results, capsys):
    assert term.main([str(term_results)]) == 0
    assert "| public.b | 5 of 6 |" in capsys.readouterr().out
    with (term_results / term.TESTS_CSV).open(newline="") as source:
        rows = list(csv.DictReader(source))
    assert [row["test"] for row in rows] == ["public.b", "hidden.a", "public.c", "public.d"]
    assert (rows[0]["failed"], rows[0]["not_implemented"], rows[0]["message_1"],
            rows[0]["count_1"], rows[0]["message_3"]) == ("6", "1", "wrong reward", "2", "exited")
    assert (rows[2]["skipped"], rows[2]["passed"]) == ("1", "5")
    assert report.SUMMARY_NAME not in {row["test"] for row in rows}


@pytest.mark.slow  # grades submissions
def test_a_batch_writes_the_files_and_diffs_for_a_similarity_check(graded_export):
    _, out = graded_export
    diffs = out / term.DIFFS
    starter = diffs / term.STARTER_FOLDER
    assert (starter / "trainer.py").read_text() == starter_files()["trainer.py"]
    ada = diffs / "Ada_Lovelace"
    assert (ada / "trainer.py").read_text() == reference_files()["trainer.py"]
    assert (ada / "run_episode.py").read_text() == reference_files()["run_episode.py"]
    patch = (ada / "trainer.py.diff").read_text()
    assert patch.startswith("--- handout/trainer.py\n+++ submission/trainer.py\n")
    assert "+            new_goal = episode_experience[-1][3].copy()" in patch
    group = diffs / "Charles_Babbage+Grace_Hopper"
    assert (group / "trainer.py.diff").read_text() == ""  # the starter itself: nothing changed


@pytest.mark.slow  # grades submissions
def test_a_regrade_of_one_student_changes_only_that_row(graded_export, tmp_path):
    export = shutil.copytree(graded_export[0], tmp_path / "export")
    out = shutil.copytree(graded_export[1], tmp_path / "grades")
    before = {row["submission"]: row for row in scores(out)}
    # Both change their files; only Ada is regraded, so only her row may change.
    for submission in ("submission_101", "submission_103"):
        (export / submission / "trainer.py").write_text(starter_files()["trainer.py"])
    assert grade.main([str(export), "--batch", "--out", str(out), "--regrade",
                       "ADA@example.edu", "--only", ONLY[0], "--jobs", "1"]) == 0
    after = {row["submission"]: row for row in scores(out)}
    assert after["submission_101"]["score"] == "0.0" and before["submission_101"]["score"] == "2.0"
    assert after["submission_102"] == before["submission_102"]
    assert after["submission_103"] == before["submission_103"]
    assert list(after) == list(before)  # same rows, same order
    with (out / term.TESTS_CSV).open(newline="") as source:
        tally = next(row for row in csv.DictReader(source) if row["test"] == "final.copies")
    assert (tally["failed"], tally["not_implemented"], tally["passed"]) == ("2", "2", "1")
    assert (out / term.DIFFS / "Ada_Lovelace" / "trainer.py.diff").read_text() == ""


@pytest.mark.slow  # grades submissions
def test_a_regrade_that_names_no_submission_is_an_error(graded_export, tmp_path, capsys):
    export, _ = graded_export
    assert grade.main([str(export), "--batch", "--out", str(tmp_path / "out"),
                       "--regrade", "nobody@example.edu"]) == 1
    assert "matches no submission" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def autograder_root(folder: Path, stamp: dict | None) -> Path:
    """An unpacked autograder zip (no .git), with ``version.json`` when ``stamp`` is given."""
    extra = {version.VERSION_FILE: (json.dumps(stamp).encode(), 0o644)} if stamp else None
    zip_path = make_autograder.build(folder / "autograder.zip", extra=extra)
    with zipfile.ZipFile(zip_path) as archive:
        archive.extractall(folder / "source")
    return folder / "source"


def test_results_json_carries_the_version_json_of_the_graders_root(tmp_path, monkeypatch):
    # Grading puts its root first on sys.path; later tests' spawned graders must not import
    # this autograder's copy of the course package.
    monkeypatch.setattr(sys, "path", list(sys.path))
    stamp = {"version": "3f2a9c1d0b-7e41c0a9d2", "commit": "3f2a9c1d0b" + "0" * 30,
             "content_sha256": "7e41c0a9d2" + "0" * 54, "dirty": False}
    root = autograder_root(tmp_path, stamp)
    submission = write_submission(tmp_path / "ada", reference_files())
    out = tmp_path / "results.json"
    assert grade.grade_to_file(submission, out, only=ONLY, jobs=1, root=root) is not None
    results = json.loads(out.read_text())
    assert results["extra_data"] == stamp
    published = next(t for t in results["tests"] if t["name"] == report.SUMMARY_NAME)
    assert "Grader version: 3f2a9c1d0b-7e41c0a9d2." in published["output"]
    assert "3f2a9c1d0b" not in results["output"]  # the always-visible part is unchanged


@pytest.mark.slow  # grades submissions
def test_a_root_without_version_json_is_unreleased_at_its_commit(graded_export, tmp_path):
    assert version.grader_version(REPO) == {"version": f"unreleased-{short_commit()}"}
    assert {row["version"] for row in scores(graded_export[1])} == {f"unreleased-{short_commit()}"}
    bare = tmp_path / "autograder"  # as unpacked on Gradescope: no version.json, no .git
    bare.mkdir()
    assert version.grader_version(bare) == {"version": "unreleased-unknown"}


def test_a_missing_git_does_not_stop_the_version(monkeypatch):
    monkeypatch.setenv("PATH", "")
    assert version.grader_version(REPO) == {"version": "unreleased-unknown"}


# --- one row per student, for an LMS --------------------------------------------------------------

def students(out: Path) -> list[dict[str, str]]:
    with (out / term.STUDENTS_CSV).open(newline="") as source:
        return list(csv.DictReader(source))


@pytest.mark.slow  # grades submissions
def test_each_member_of_a_group_gets_the_groups_score(graded_export):
    _, out = graded_export
    rows = {row["email"] or row["student"]: row for row in students(out)}
    assert set(rows) == {"ada@example.edu", "charles@example.edu", "grace@example.edu",
                         "submission_103"}
    charles, grace = rows["charles@example.edu"], rows["grace@example.edu"]
    group = next(row for row in scores(out) if row["submission"] == "submission_102")
    assert (charles["name"], charles["sid"]) == ("Charles Babbage", "20260002")
    assert (grace["name"], grace["sid"]) == ("Grace Hopper", "20260003")
    for member in (charles, grace):
        assert (member["score"], member["max_score"], member["submission"], member["version"],
                member["group_size"]) == (group["score"], group["max_score"], "submission_102",
                                          group["version"], "2")
    assert rows["ada@example.edu"]["group_size"] == "1"


def test_a_student_no_lms_can_match_is_warned():
    rows = [{"student": "submission_103", "submission": "submission_103", "sid": "", "email": ""},
            {"student": "Ada", "submission": "submission_101", "sid": "1", "email": "a@x"},
            {"student": "Ada_again", "submission": "submission_104", "sid": "1", "email": "a@x"}]
    warnings = term.student_warnings(rows)
    assert len(warnings) == 2
    assert "submission_103 has no sid or email" in warnings[0]
    assert "1 is on two rows (submission_101 and submission_104)" in warnings[1]


# --- one grader version per scores.csv ------------------------------------------------------------

def restamp(out: Path, label: str, submissions: set[str] | None = None) -> None:
    """Rewrite scores.csv as if some rows (all without ``submissions``) came from ``label``."""
    rows = scores(out)
    for row in rows:
        if submissions is None or row["submission"] in submissions:
            row["version"] = label
    report.write_scores_csv(rows, out / term.SCORES_CSV)


@pytest.mark.slow  # grades submissions
def test_a_regrade_that_would_mix_versions_is_refused_before_grading(graded_export, tmp_path,
                                                                       capsys):
    export, graded = graded_export
    out = shutil.copytree(graded, tmp_path / "grades")
    restamp(out, "3f2a9c1d0b-7e41c0a9d2")
    before = (out / term.SCORES_CSV).read_bytes()
    results = out / "Ada_Lovelace" / "results.json"
    graded_at = results.stat().st_mtime_ns
    assert grade.main([str(export), "--batch", "--out", str(out), "--regrade",
                       "ada@example.edu", "--only", ONLY[0]]) == 1
    error = capsys.readouterr().err.splitlines()[-1]  # after the export's own notes
    assert error.startswith("python -m course.grade: error: ")
    assert "2 row(s) that this regrade leaves were graded by 3f2a9c1d0b-7e41c0a9d2" in error
    assert "--allow-mixed-versions" in error
    assert (out / term.SCORES_CSV).read_bytes() == before
    assert results.stat().st_mtime_ns == graded_at  # nothing was graded


@pytest.mark.slow  # grades submissions
def test_allow_mixed_versions_writes_them_and_names_the_rows_that_differ(graded_export, tmp_path,
                                                                          capsys):
    export, graded = graded_export
    out = shutil.copytree(graded, tmp_path / "grades")
    restamp(out, "3f2a9c1d0b-7e41c0a9d2")
    assert grade.main([str(export), "--batch", "--out", str(out), "--regrade",
                       "ada@example.edu", "--only", ONLY[0], "--jobs", "1",
                       "--allow-mixed-versions"]) == 0
    assert {row["submission"]: row["version"] for row in scores(out)} == {
        "submission_101": f"unreleased-{short_commit()}",
        "submission_102": "3f2a9c1d0b-7e41c0a9d2", "submission_103": "3f2a9c1d0b-7e41c0a9d2"}
    error = capsys.readouterr().err
    assert (f"WARNING: scores.csv mixes 2 grader versions, so its rows were not all graded "
            f"alike: unreleased-{short_commit()} in 1 row (Ada_Lovelace); 3f2a9c1d0b-7e41c0a9d2 "
            "in 2 rows (Charles_Babbage+Grace_Hopper, submission_103)") in error


@pytest.mark.slow  # grades submissions
def test_rebuilding_the_table_reports_mixed_versions(graded_export, tmp_path, capsys):
    out = shutil.copytree(graded_export[1], tmp_path / "grades")
    restamp(out, "old-release", {"submission_103"})
    assert term.main([str(out)]) == 0
    captured = capsys.readouterr()
    assert "WARNING: scores.csv mixes 2 grader versions" in captured.err
    assert "old-release in 1 row (submission_103)" in captured.err
    restamp(out, "old-release")
    assert term.main([str(out)]) == 0
    assert "every row of scores.csv (3) carries grader version old-release" in \
        capsys.readouterr().out


# --- grading with a released autograder -----------------------------------------------------------

STAMP = {"version": "3f2a9c1d0b-7e41c0a9d2", "commit": "3f2a9c1d0b" + "0" * 30,
         "content_sha256": "7e41c0a9d2" + "0" * 54, "dirty": False}


def release_zip(folder: Path, stamp: dict | None = STAMP) -> Path:
    extra = {version.VERSION_FILE: (json.dumps(stamp).encode(), 0o644)} if stamp else None
    return make_autograder.build(folder / "autograder.zip", extra=extra)


@pytest.mark.slow  # grades submissions
def test_a_batch_with_a_release_gives_every_row_the_releases_version(tmp_path, capsys):
    export = tmp_path / "export"  # the group alone: one grading is enough here
    write_submission(export / "submission_102", starter_files())
    (export / term.METADATA_FILE).write_text(METADATA)
    out = tmp_path / "grades"
    assert grade.main([str(export), "--batch", "--out", str(out), "--release",
                       str(release_zip(tmp_path)), "--only", ONLY[0], "--jobs", "1"]) == 0
    assert [row["version"] for row in scores(out)] == [STAMP["version"]]
    assert [row["version"] for row in students(out)] == [STAMP["version"]] * 2
    group = json.loads((out / "Charles_Babbage+Grace_Hopper" / "results.json").read_text())
    assert group["extra_data"] == STAMP
    assert capsys.readouterr().out.rstrip().endswith(
        f"every row of scores.csv (1) carries release {STAMP['version']}")


@pytest.mark.slow  # grades submissions
def test_a_regrade_with_a_release_beside_other_versions_is_refused(graded_export, tmp_path,
                                                                    capfd):
    export, graded = graded_export
    out = shutil.copytree(graded, tmp_path / "grades")  # graded by this checkout
    assert grade.main([str(export), "--batch", "--out", str(out), "--release",
                       str(release_zip(tmp_path)), "--regrade", "ada@example.edu",
                       "--only", ONLY[0]]) == 1
    assert f"graded by unreleased-{short_commit()}, not by this grader " \
        f"({STAMP['version']})" in capfd.readouterr().err
    assert {row["version"] for row in scores(out)} == {f"unreleased-{short_commit()}"}


@pytest.mark.slow  # grades submissions
def test_an_autograder_without_version_json_is_refused_as_a_release(graded_export, tmp_path,
                                                                    capsys):
    export, _ = graded_export
    assert grade.main([str(export), "--batch", "--out", str(tmp_path / "out"), "--release",
                       str(release_zip(tmp_path, stamp=None))]) == 1
    error = capsys.readouterr().err
    assert "Traceback" not in error
    error = error.splitlines()[-1]
    assert error.startswith("python -m course.grade: error: --release ")
    assert "no version.json" in error and "course.release" in error
    assert not (tmp_path / "out").exists()


def test_release_report_says_when_a_row_is_not_the_releases():
    rows = [{"student": "a", "version": "r1"}, {"student": "b", "version": "r1"}]
    assert term.release_report(rows, "r1") == (
        True, "every row of scores.csv (2) carries release r1")
    assert term.release_report(rows, "r2") == (
        False, "WARNING: the rows of scores.csv carry r1, not release r2")
    agree, line = term.release_report([*rows, {"student": "c", "version": "r2"}], "r2")
    assert not agree and "r2 in 1 row (c); r1 in 2 rows (a, b)" in line
