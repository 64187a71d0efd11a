"""Course tooling: a term's grading. A Gradescope export's names reach scores.csv, a broken
export stops with one line, the per-test failure table counts and orders failures, the diffs for
a similarity check are written, a regrade changes only its own rows, and every result says which
grader version produced it."""

import csv
import json
import shutil
import subprocess
import zipfile
from pathlib import Path

import pytest

from course import grade, make_autograder, report, term, version
from course.tests.test_grader import reference_files, starter_files, write_submission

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
    grade.grade_batch(export, out, only=ONLY, jobs=1)
    return export, out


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
    assert lines[1] == ("| public.b | 6 of 6 | 1 | 0 | 2x `wrong reward`; 1x `timed out`; "
                        "1x `exited` |")
    assert lines[2].startswith("| hidden.a (hidden) | 2 of 6 | 0 | 0 | 2x `wrong goal` |")
    assert len(lines) == 4 and "public.d" not in table  # passed for everyone: one line says so
    assert "1 of 4 graded tests passed for everyone" in table


def test_the_printed_table_stays_short(term_results, monkeypatch):
    monkeypatch.setattr(term, "MAX_TABLE_ROWS", 1)
    table = term.markdown_table(term.tally_tests(term.read_results(term_results)), 6)
    assert "| public.b |" in table and "| hidden.a" not in table
    assert "... and 2 more tests that someone failed or skipped: see tests.csv." in table


def test_tests_csv_is_rebuilt_from_results_without_grading(term_results, capsys):
    assert term.main([str(term_results)]) == 0
    assert "| public.b | 6 of 6 |" in capsys.readouterr().out
    with (term_results / term.TESTS_CSV).open(newline="") as source:
        rows = list(csv.DictReader(source))
    assert [row["test"] for row in rows] == ["public.b", "hidden.a", "public.c", "public.d"]
    assert (rows[0]["failed"], rows[0]["not_implemented"], rows[0]["message_1"],
            rows[0]["count_1"], rows[0]["message_3"]) == ("6", "1", "wrong reward", "2", "exited")
    assert (rows[2]["skipped"], rows[2]["passed"]) == ("1", "5")
    assert report.SUMMARY_NAME not in {row["test"] for row in rows}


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


def test_results_json_carries_the_version_json_of_the_graders_root(tmp_path):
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


def test_a_root_without_version_json_is_unreleased_at_its_commit(graded_export, tmp_path):
    assert version.grader_version(REPO) == {"version": f"unreleased-{short_commit()}"}
    assert {row["version"] for row in scores(graded_export[1])} == {f"unreleased-{short_commit()}"}
    bare = tmp_path / "autograder"  # as unpacked on Gradescope: no version.json, no .git
    bare.mkdir()
    assert version.grader_version(bare) == {"version": "unreleased-unknown"}


def test_a_missing_git_does_not_stop_the_version(monkeypatch):
    monkeypatch.setenv("PATH", "")
    assert version.grader_version(REPO) == {"version": "unreleased-unknown"}
