"""Course tooling: one table of the graded tests (points, visibility, public twins), printed by
``python -m course.grade --list`` and generated into the staff page course/HIDDEN_TESTS.md."""

import ast
import json
from pathlib import Path

from course.build import make_handout
from course.docs import listing
from course.grade import grade
from course.grade.graded_tests import build_suite

REPO = Path(__file__).resolve().parents[2]


def public_test_names(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    return {node.name for node in tree.body
            if isinstance(node, ast.FunctionDef) and node.name.startswith("test_")}


def test_every_public_twin_is_a_test_that_ships_in_the_handout():
    _, tests = build_suite()
    twins = {twin for test in tests for twin in test.public_twins}
    assert twins
    shipped = set(make_handout.handout_files(REPO))
    for twin in twins:
        file, name = twin.split("::")
        assert file in shipped and file.startswith("tests/"), twin
        assert name in public_test_names(REPO / file), twin


def test_list_prints_every_graded_test_with_its_points_and_visibility(capsys):
    assert grade.main(["--list"]) == 0
    printed = capsys.readouterr().out.splitlines()
    _, tests = build_suite()
    points = listing.load_points()
    for test in tests:
        row = next(line for line in printed if line.split()[:1] == [test.name])
        assert row.split()[1:3] == [f"{points[test.name]['points']:g}",
                                    points[test.name]["visibility"]]
    total = sum(entry["points"] for entry in points.values())
    assert f"{len(tests)} graded tests, {total:g} points" in printed[-1]


def test_hiding_a_graded_test_says_that_its_public_twin_still_ships(tmp_path):
    _, tests = build_suite()
    points = listing.load_points()
    shown = next(test for test in tests
                 if test.public_twins and points[test.name]["visibility"] == "visible")
    before = make_handout.shipping_twin_notes()
    points[shown.name] = {**points[shown.name], "visibility": "after_published"}
    path = tmp_path / "points.json"
    path.write_text(json.dumps({"tests": points}))
    notes = make_handout.shipping_twin_notes(path)
    assert len(notes) == len(before) + 1
    assert any(note.startswith(f"note: {shown.name} is hidden") and shown.public_twins[0] in note
               for note in notes)
    row = next(row for row in listing.rows(tests, points) if row["test"] == shown.name)
    assert row["public twin"].endswith("(twin ships)")


def test_the_staff_page_of_hidden_tests_agrees_with_the_points_file():
    assert listing.main(["--check"]) == 0


def test_the_staff_page_lists_the_hidden_tests_only():
    _, tests = build_suite()
    points = listing.load_points()
    page = listing.hidden_tests_page(tests, points)
    rows = [line.split("|")[1].strip() for line in page.splitlines()
            if line.startswith("| ") and not line.startswith("| test ")]
    assert rows == [t.name for t in tests if points[t.name]["visibility"] != "visible"]
