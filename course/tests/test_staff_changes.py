"""Course tooling: the routine changes of a term's staff work without touching the tooling.

Changing points, adding a graded test and editing a prompt each reach the grade, the tables and
the handout; the tooling's other tests read the points and the prompts from the assignment's own
files, so none of these changes breaks them.
"""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from course.build.markers import find_regions, make_starter
from course.docs import grading_summary, listing
from course.grade import grade, report
from course.grade.graded_tests import build_suite, relabel
from course.grade.graded_tests.base import GradedTest
from course.grade.submission import STUDENT_FILES

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture
def reference(tmp_path):
    folder = tmp_path / "reference"
    folder.mkdir()
    for name in STUDENT_FILES:
        (folder / name).write_text((REPO / name).read_text())
    return folder


def points_file(tmp_path, change):
    points = json.loads(grade.DEFAULT_POINTS.read_text())
    change(points["tests"])
    path = tmp_path / "points.json"
    path.write_text(json.dumps(points))
    return path


def test_changed_points_reach_the_grade_the_list_and_the_homework_table(tmp_path, reference):
    def five_more(tests):
        tests["final.copies"]["points"] += 5

    path = points_file(tmp_path, five_more)
    points = json.loads(path.read_text())["tests"]
    grading = grade.grade_submission(reference, points_path=path, only=["final.copies"], jobs=1)
    assert grading.score == grading.max_score == points["final.copies"]["points"]
    _, tests = build_suite()
    row = next(r for r in listing.rows(tests, points) if r["test"] == "final.copies")
    assert row["points"] == f"{points['final.copies']['points']:g}"
    table = grading_summary.grading_table(points, {}, grade.DEFAULT_MEMORY_MB)
    total = sum(entry["points"] for entry in points.values())
    assert f"**{total:g}**" in table


def test_an_added_graded_test_is_graded_listed_and_counted(tmp_path, reference, monkeypatch):
    built = relabel.build

    def with_one_more():
        groups, tests = built()
        basic = next(test for test in tests if test.name == "final.copies")
        extra = GradedTest("final.stores_something", "her_type 'final' stores transitions",
                           basic.group, basic.probes[:1], lambda data: "stored")
        return groups, [*tests, extra]

    monkeypatch.setattr(relabel, "build", with_one_more)

    def add_entry(tests):
        tests["final.stores_something"] = {"points": 4, "visibility": "after_published"}

    path = points_file(tmp_path, add_entry)
    grading = grade.grade_submission(reference, points_path=path,
                                     only=["final.copies", "final.stores_something"], jobs=1)
    assert [t.status for t in grading.tests] == ["passed", "passed"]
    assert grading.counts(public=False) == (1, 1)
    assert "Hidden tests: 1 of 1 passed." in report.summary(grading)
    _, tests = build_suite()
    points = json.loads(path.read_text())["tests"]
    assert "final.stores_something" in [row["test"] for row in listing.rows(tests, points)]
    assert "final.stores_something" in listing.hidden_tests_page(tests, points)


def test_an_edited_prompt_reaches_the_starter_the_grader_diffs_against(tmp_path):
    root = tmp_path / "root"
    root.mkdir()
    for name in STUDENT_FILES:
        (root / name).write_text((REPO / name).read_text())
    source = (root / "trainer.py").read_text()
    region = find_regions(source, "trainer.py")[0]
    lines = source.splitlines(keepends=True)
    todo = next(i for i in range(region.begin, region.end) if "# TODO:" in lines[i])
    lines.insert(todo + 1, f"{region.indent}# Hint: a new hint for this term.\n")
    (root / "trainer.py").write_text("".join(lines))
    starters = grade.reference_starters(root)
    assert "# Hint: a new hint for this term." in starters["trainer.py"]
    assert starters["trainer.py"] == make_starter((root / "trainer.py").read_text(), "trainer.py")


# make_bands.py with its runner replaced by one that writes finished runs of made-up numbers:
# the merge, the measurement record and the pages' tables are make_bands' own.
FAKE_BANDS = ("import sys; from research import make_bands; "
              "from research.tests.test_make_bands import write_run; "
              "make_bands.run_missing = lambda runs, log_root, workers: "
              "[write_run(log_root, run, num_epochs=run.num_epochs) for run in runs]; "
              "sys.exit(make_bands.main(sys.argv[1:]))")
DOC_CHECKS = ["tests/test_main_cli.py::test_the_documented_runs_are_the_runs_of_experiments_py",
              "research/tests/test_make_bands.py::"
              "test_expected_results_tables_are_generated_from_the_bands_file"]


def run_in(repo, *command):
    return subprocess.run([sys.executable, *command], cwd=repo, capture_output=True, text=True,
                          timeout=600)


@pytest.mark.slow
def test_a_run_with_other_epochs_is_caught_until_pages_and_bands_agree_then_released(tmp_path):
    repo = tmp_path / "repo"
    shutil.copytree(REPO, repo, ignore=shutil.ignore_patterns(
        ".git", ".venv*", "dist", "logs", "__pycache__", "*.pt", "figures"))
    experiments = repo / "experiments.py"
    experiments.write_text(experiments.read_text().replace("bit_flip(25, 1000,",
                                                           "bit_flip(25, 800,"))

    stale = run_in(repo, "-m", "pytest", "-q", "-p", "no:cacheprovider", *DOC_CHECKS)
    assert stale.returncode == 1 and "3 failed" in stale.stdout, stale.stdout[-2000:]

    for page in ("README.md", "HOMEWORK.md"):  # what the guide's row says to edit by hand
        text = (repo / page).read_text()
        text = text.replace("--num_bits 25 --num_epochs 1000", "--num_bits 25 --num_epochs 800")
        (repo / page).write_text(text.replace("--num_bits=25 --num_epochs=1000",
                                              "--num_bits=25 --num_epochs=800"))
    bands = run_in(repo, "-c", FAKE_BANDS, "--only", "3c", "--log_root", str(tmp_path / "bands"))
    assert bands.returncode == 0, bands.stderr
    entries = {entry["name"]: entry for entry in json.loads(
        (repo / "expected_results.json").read_text())["runs"]}
    assert entries["bit_flip_25bits_final"]["num_epochs"] == 800
    assert entries["bit_flip_6bits_final"]["num_epochs"] == 250  # the others are kept

    agreed = run_in(repo, "-m", "pytest", "-q", "-p", "no:cacheprovider", *DOC_CHECKS)
    assert agreed.returncode == 0, agreed.stdout[-2000:]
    git = ["git", "-c", "user.name=TA", "-c", "user.email=ta@example.edu"]
    for step in (["init", "-q"], ["add", "-A"], ["commit", "-q", "-m", "3(c) at 800 epochs"]):
        subprocess.run([*git, *step], cwd=repo, check=True, capture_output=True)
    release = run_in(repo, "-m", "course.release", "--out", str(tmp_path / "release"))
    assert release.returncode == 0, release.stderr
