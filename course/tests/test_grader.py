"""Course tooling: the grader gives the reference full marks and the starter none, writes
Gradescope's results.json, grades a folder of submissions, and the autograder zip works alone."""

import ast
import json
import os
import subprocess
import sys
import zipfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from course.build import make_autograder
from course.build.markers import find_regions, make_starter, stub
from course.docs import listing
from course.grade import grade, report
from course.grade.graded_tests import build_suite
from course.grade.submission import STUDENT_FILES, find_submission
from course.term import batch

REPO = Path(__file__).resolve().parents[2]


def write_submission(folder, files):
    folder.mkdir(parents=True)
    for name, text in files.items():
        (folder / name).write_text(text)
    return folder


def reference_files():
    return {name: (REPO / name).read_text() for name in STUDENT_FILES}


def starter_files():
    return {name: make_starter(text, name) for name, text in reference_files().items()}


def assignment_points():
    """Points and visibility of every graded test, as course/points.json gives them."""
    _, tests = build_suite()
    return listing.load_points(grade.DEFAULT_POINTS, tests)


def total_points():
    return sum(entry["points"] for entry in assignment_points().values())


def count_tests(public):
    """How many graded tests are shown at once (public) or hidden."""
    return sum((entry["visibility"] == "visible") == public
               for entry in assignment_points().values())


@pytest.fixture(scope="module")
def graded(tmp_path_factory):
    """The reference (through the command line, to its results.json) and the starter."""
    folder = tmp_path_factory.mktemp("grades")
    reference = write_submission(folder / "reference", reference_files())
    starter = write_submission(folder / "starter", starter_files())
    out = folder / "reference.json"
    with ThreadPoolExecutor(2) as pool:
        cli = pool.submit(grade.main, [str(reference), "--out", str(out), "--jobs", "1"])
        starter_grading = pool.submit(grade.grade_submission, starter, jobs=1)
        assert cli.result() == 0
        return json.loads(out.read_text()), starter_grading.result()


def test_graded_test_modules_import_the_shared_types_not_the_package_that_assembles_them():
    # The package imports every module to build the suite; a module importing the package back
    # would be a cycle, so the modules take their types from graded_tests.base.
    package = REPO / "course" / "grade" / "graded_tests"
    importing_the_package = []
    for module in sorted(package.glob("*.py")):
        if module.name == "__init__.py":
            continue
        for node in ast.walk(ast.parse(module.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module == "course.grade.graded_tests":
                importing_the_package.append(module.name)
            if isinstance(node, ast.Import) and any(
                    alias.name == "course.grade.graded_tests" for alias in node.names):
                importing_the_package.append(module.name)
    assert importing_the_package == []


def test_points_file_names_every_graded_test_once():
    _, tests = build_suite()
    points = listing.load_points(grade.DEFAULT_POINTS, tests)  # raises for a missing or extra name
    assert sorted(points) == sorted(test.name for test in tests)
    assert total_points() > 0 and 0 < count_tests(public=True) < len(points)


def test_a_points_file_without_a_graded_test_is_refused(tmp_path):
    _, tests = build_suite()
    points = json.loads(grade.DEFAULT_POINTS.read_text())
    dropped = tests[0].name
    del points["tests"][dropped]
    path = tmp_path / "points.json"
    path.write_text(json.dumps(points))
    with pytest.raises(ValueError, match=dropped):
        listing.load_points(path, tests)


def graded_tests(results):
    return [test for test in results["tests"] if test["name"] != report.SUMMARY_NAME]


def summary_entry(results):
    return next(test for test in results["tests"] if test["name"] == report.SUMMARY_NAME)


@pytest.mark.slow  # grades submissions
def test_reference_gets_full_marks_in_gradescope_format(graded):
    results, _ = graded
    assert report.total_score(results) == total_points()
    assert {"execution_time", "output", "output_visibility", "visibility", "tests"} <= set(results)
    for test in graded_tests(results):
        assert set(test) == {"name", "score", "max_score", "output", "visibility"}
        assert test["score"] == test["max_score"], test
        assert "PASSED" in test["output"]
    public, hidden, total = count_tests(public=True), count_tests(public=False), total_points()
    assert f"All {public} public tests passed." in results["output"]
    assert f"Score: {total:g} / {total:g}" in summary_entry(results)["output"]
    assert f"Hidden tests: {hidden} of {hidden} passed." in summary_entry(results)["output"]


@pytest.mark.slow  # grades submissions
def test_results_show_the_diff_against_the_starter_once_published(graded):
    results, _ = graded
    published = summary_entry(results)
    assert published["visibility"] == "after_published" and published["max_score"] == 0
    assert "--- handout/trainer.py" in published["output"]
    source = (REPO / "trainer.py").read_text()
    lines = source.splitlines()
    for region in find_regions(source, "trainer.py"):
        raise_line = stub(region).splitlines()[len(region.prompt)]  # the line after the prompt
        assert f"-{raise_line}" in published["output"]
        body = lines[region.begin + 1:region.end]
        solution = body[next(i for i, line in enumerate(body) if "END PROMPT" in line) + 1:]
        # The longest line: the handout builder keeps such lines out of the starter.
        assert f"+{max(solution, key=len)}" in published["output"]


@pytest.mark.slow  # grades submissions
def test_nothing_visible_before_publication_tells_a_hidden_result_or_the_total(graded):
    results, _ = graded
    assert "score" not in results  # Gradescope adds up the tests' scores itself
    visible = results["output"]
    assert "Hidden tests:" not in visible and "Score:" not in visible
    assert f"/ {total_points():g}" not in visible
    assert "--- handout/" not in visible  # the diff waits for publication
    hidden = [test for test in graded_tests(results) if test["visibility"] != "visible"]
    assert hidden and all(test["visibility"] == "after_published" for test in hidden)
    for test in hidden:
        assert test["name"] not in visible


@pytest.mark.slow  # grades submissions
def test_starter_scores_nothing_on_any_todo_test(graded):
    _, starter = graded
    assert starter.score == 0
    scored = [t for t in starter.tests if t.max_score > 0]
    assert scored and all(t.status == "failed" for t in scored)
    assert all("not implemented yet" in t.message for t in scored)
    assert [t.name for t in starter.tests if t.status == "passed"] == ["no_hindsight.unchanged"]
    assert "public tests passed" not in report.summary(starter).lower()


def test_summary_never_says_all_passed_while_a_hidden_test_failed():
    grading = report.Grading(tests=[
        report.TestResult("a", "", 1, 1, "visible", "passed", ""),
        report.TestResult("b", "", 0, 2, "after_published", "failed", "wrong"),
        report.TestResult("c", "", 1, 1, "hidden", "passed", ""),
    ])
    text = report.summary(grading)
    assert "All 1 public tests passed." in text and "Hidden tests: 1 of 2 passed." in text
    assert "all tests passed" not in text.lower()


def test_the_shallowest_copy_of_each_file_is_graded_and_named(tmp_path):
    archive = tmp_path / "hw.zip"
    with zipfile.ZipFile(archive, "w") as out:
        out.writestr("__MACOSX/hw/._trainer.py", "junk")
        out.writestr("hw/old/trainer.py", "old")
        out.writestr("hw/trainer.py", "new")
        out.writestr("hw/src/run_episode.py", "episode")
        out.writestr("hw/report.pdf", "pdf")
    submission = find_submission(archive)
    assert submission.files == {"trainer.py": b"new", "run_episode.py": b"episode"}
    assert any("graded the shallowest, hw/trainer.py" in note for note in submission.notes)
    assert find_submission(tmp_path / "missing.zip").problem


def test_a_folder_holding_only_one_zip_is_graded_from_the_zip(tmp_path):
    folder = tmp_path / "alice"
    folder.mkdir()
    (folder / "README.txt").write_text("my submission")
    with zipfile.ZipFile(folder / "hw3.zip", "w") as out:
        out.writestr("hw3/trainer.py", "new")
        out.writestr("hw3/run_episode.py", "episode")
    submission = find_submission(folder)
    assert submission.files == {"trainer.py": b"new", "run_episode.py": b"episode"}
    assert any("hw3.zip" in note for note in submission.notes)


def test_a_zip_beside_the_student_files_is_ignored(tmp_path):
    folder = tmp_path / "alice"
    folder.mkdir()
    (folder / "trainer.py").write_text("loose")
    with zipfile.ZipFile(folder / "old.zip", "w") as out:
        out.writestr("trainer.py", "zipped")
    assert find_submission(folder).files == {"trainer.py": b"loose"}


@pytest.mark.slow  # grades submissions
def test_a_folder_of_submissions_gives_one_result_each_and_a_csv(tmp_path):
    folder = tmp_path / "submissions"
    write_submission(folder / "alice", reference_files())
    write_submission(folder / "bob", {"notes.txt": "forgot the files"})
    (folder / "carol.zip").write_bytes(b"not a zip at all")
    with zipfile.ZipFile(folder / "dave.zip", "w") as archive:
        for name, text in reference_files().items():
            archive.writestr(f"dave_hw3/{name}", text)
    out = tmp_path / "grades"
    rows = batch.grade_batch(folder, out, only=["final.copies"], jobs=2)
    assert [row["student"] for row in rows] == ["alice", "bob", "carol", "dave"]
    assert [row["score"] for row in rows] == [2, 0, 0, 2]
    assert [row.get("changed_given_code") for row in rows] == ["", "", "", ""]
    for student in ("alice", "bob", "carol", "dave"):
        assert json.loads((out / student / "results.json").read_text())["tests"]
    carol = json.loads((out / "carol" / "results.json").read_text())
    assert "neither a zip nor a folder" in carol["output"]
    lines = (out / "scores.csv").read_text().splitlines()
    assert lines[0].startswith("student,score,max_score") and len(lines) == 5


def test_a_grader_failure_still_writes_a_visible_results_json(tmp_path):
    points = tmp_path / "points.json"
    points.write_text('{"tests": {}}')
    out = tmp_path / "results.json"
    assert grade.main([str(REPO), "--out", str(out), "--points", str(points)]) == 1
    results = json.loads(out.read_text())
    assert results["score"] == 0 and results["visibility"] == "visible"
    assert "autograder itself failed" in results["output"] and "no points for" in results["output"]


@pytest.mark.slow  # grades submissions
def test_autograder_zip_grades_on_its_own(tmp_path):
    zip_path = make_autograder.build(tmp_path / "autograder.zip")
    root = tmp_path / "autograder"
    with zipfile.ZipFile(zip_path) as archive:
        names = set(archive.namelist())
        archive.extractall(root / "source")
        modes = {info.filename: info.external_attr >> 16 for info in archive.infolist()}
    assert {"setup.sh", "run_autograder", "requirements.txt", "course/points.json",
            "course/grade/graded_tests/relabel.py", "course/grade/probe.py",
            "bit_flip_env.py"} <= names
    assert modes["run_autograder"] & 0o111 and modes["setup.sh"] & 0o111
    assert not {n for n in names if n.startswith(("tests/", "course/tests/")) or "__pycache__" in n}
    assert not {n for n in names if n.startswith("course/") and n.endswith(".md")}  # staff pages
    # The solution is not on the grading machine: the student files are the starters.
    assert "np.random.randint(t, num_steps)" not in (root / "source" / "trainer.py").read_text()
    for script in ("setup.sh", "run_autograder"):
        (root / "source" / script).chmod(0o755)
    write_submission(root / "submission", reference_files())
    env = dict(os.environ, AUTOGRADER_ROOT=str(root), PYTHON=sys.executable,
               GRADER_ARGS="--only final.copies --only run_episode.greedy_action")
    result = subprocess.run(["bash", str(root / "source" / "run_autograder")], env=env,
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    results = json.loads((root / "results" / "results.json").read_text())
    points = assignment_points()
    expected = points["final.copies"]["points"] + points["run_episode.greedy_action"]["points"]
    assert report.total_score(results) == expected, results["output"]


def edited_train():
    files = reference_files()
    old = "success_rate=successes / config.num_episodes,"
    assert files["trainer.py"].count(old) == 1
    files["trainer.py"] = files["trainer.py"].replace(old, "success_rate=1.0,") + (
        "\n\ndef _helper():\n    return 0\n\n\nimport bit_flip_env\nbit_flip_env.X = 1\n")
    return files


def test_changes_outside_the_todos_are_listed_for_the_student(tmp_path):
    submission = write_submission(tmp_path / "edited", edited_train())
    grading = grade.grade_submission(submission, only=["final.copies"], jobs=1)
    note = report.results_json(grading)["output"]
    assert "Changes outside the TODO regions: the grader runs the handout's given code" in note
    assert "train() changed (lines" in note
    assert "_helper() added" in note and "bit_flip_env.X = 1 added" in note
    assert batch.changed_given_code(grading.changes).startswith("trainer.py: train() changed")
    assert "_helper" not in batch.changed_given_code(grading.changes)  # a helper is no change


def test_changed_only_lists_just_the_students_who_changed_given_code(tmp_path, capsys):
    folder = tmp_path / "submissions"
    write_submission(folder / "alice", reference_files())
    write_submission(folder / "erin", edited_train())
    assert grade.main([str(folder), "--batch", "--changed-only", "--out", str(tmp_path / "o")]) \
        == 0
    printed = capsys.readouterr().out
    assert "erin: trainer.py: train() changed" in printed and "alice" not in printed
    lines = (tmp_path / "o" / "changed.csv").read_text().splitlines()
    assert lines[0] == "student,changed_given_code" and len(lines) == 2
    assert lines[1].startswith("erin,")


def test_added_helpers_and_module_level_names_are_not_changes_to_given_code(tmp_path):
    files = reference_files()
    files["trainer.py"] = files["trainer.py"].replace("\nclass HERType(", (
        "\n_RNG = np.random.default_rng()\n\n\ndef _store_relabeled(buffer, *transition):\n"
        "    buffer.add(*transition)\n\n\nclass HERType("), 1)
    submission = write_submission(tmp_path / "helpers", files)
    grading = grade.grade_submission(submission, only=["final.copies"], jobs=1)
    note = report.results_json(grading)["output"]
    assert batch.changed_given_code(grading.changes) == ""
    assert "Helpers you added" in note and "_RNG = np.random.default_rng() added" in note
    assert "_store_relabeled() added" in note
    assert "Changes outside the TODO regions" not in note and "not graded" not in note


def test_a_call_added_at_module_level_is_named_as_a_call_beside_its_helper():
    from course.grade.changes import changes_outside_regions

    starter = starter_files()["trainer.py"]
    changes = changes_outside_regions(starter,
                                      starter + "\n\ndef _setup():\n    pass\n\n\n_setup()\n")
    assert [(str(change).split(" (")[0], change.given) for change in changes] == \
        [("_setup() added", False), ("the call _setup() added", True)]


def test_an_added_statement_that_rebinds_a_given_name_is_a_change(tmp_path):
    files = reference_files()
    files["trainer.py"] += "\n\nReplayBuffer = list\n"
    submission = write_submission(tmp_path / "rebinds", files)
    grading = grade.grade_submission(submission, only=["final.copies"], jobs=1)
    assert batch.changed_given_code(grading.changes) == "trainer.py: ReplayBuffer = list added " \
        f"(line {files['trainer.py'].count(chr(10))})"
