"""Course tooling: HOMEWORK.md's grading table is generated from course/points.json."""

import json

import pytest

from course.docs import grading_summary
from course.grade.grade import DEFAULT_POINTS


def test_homeworks_grading_table_agrees_with_the_points_file():
    assert grading_summary.main(["--check"]) == 0


def test_table_follows_a_change_of_points():
    points = json.loads(DEFAULT_POINTS.read_text())["tests"]
    name = next(n for n in points if n.startswith("random."))
    before = grading_summary.grading_table(points, {"relabel": 60.0}, 4096)
    points[name] = {**points[name], "points": points[name]["points"] + 5}
    after = grading_summary.grading_table(points, {"relabel": 60.0}, 4096)
    random_row = next(line for line in after.splitlines() if "`random`" in line)
    old_row = next(line for line in before.splitlines() if "`random`" in line)
    old_points = float(old_row.split("|")[2])
    assert float(random_row.split("|")[2]) == old_points + 5
    total = sum(entry["points"] for entry in points.values())
    assert f"**{total:g}**" in after


def test_hidden_points_are_those_not_visible_at_once():
    points = {"final.copies": {"points": 2, "visibility": "visible"},
              "final.length_one": {"points": 3, "visibility": "after_published"}}
    table = grading_summary.grading_table(points, {"relabel_final": 60.0}, 1024)
    assert "| Problem 2: `final` | 5 | 3 |" in table
    assert "memory limit of 1 GB" in table


def test_a_test_of_no_known_part_stops_the_table():
    points = {"sawyer.learns": {"points": 5, "visibility": "visible"}}
    with pytest.raises(ValueError, match="sawyer"):
        grading_summary.grading_table(points, {}, 4096)
