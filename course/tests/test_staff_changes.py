"""Course tooling: the routine changes of a term's staff work without touching the tooling.

Changing points, adding a graded test and editing a prompt each reach the grade, the tables and
the handout; the tooling's other tests read the points and the prompts from the assignment's own
files, so none of these changes breaks them.
"""

import json
from pathlib import Path

import pytest

from course import grade, grading_summary, listing, report
from course.graded_tests import GradedTest, build_suite, relabel
from course.markers import find_regions, make_starter

REPO = Path(__file__).resolve().parents[2]
STUDENT_FILES = ("trainer.py", "run_episode.py")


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
