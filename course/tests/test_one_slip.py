"""Course tooling: one slip costs points once, and course/README.md's one-slip table is current.

The table gives what grading every fill of course/docs/one_slip.py (one TODO region filled with
one slip, the reference elsewhere) on every test takes: minutes, since each submission is trained,
so ``python -m course.one_slip --write`` grades them and writes the table with the digest of its
inputs, and a fast test here fails while the grader, the reference or the fills differ from what
that grading read. Four slips of form, each against one instruction of the handout, must fail
exactly the graded test of that instruction and keep every other point, training included (the
table), with a message naming the instruction (graded here, on that test's group); and the public
tests that fail must be exactly that instruction's, with a message naming it.
"""

import shutil
import subprocess
import sys
import xml.etree.ElementTree as ElementTree
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from course.docs import graded_tables, one_slip
from course.tests import fills

REPO = Path(__file__).resolve().parents[2]

# slip -> (the graded test that fails, words of its message,
#          the public test that fails, words of its assertion message)
SLIPS = {
    "gradient_tracking_on": (
        "run_episode.network_input", "torch.no_grad()",
        "tests/test_run_episode.py::test_network_sees_one_float32_row_without_gradient_tracking",
        "without gradient tracking"),
    "float64_observation_kept": (
        "run_episode.float32", "NumPy float32 array",
        "tests/test_run_episode.py::test_transition_arrays_are_float32", "float32 arrays"),
    "numpy_bool_succeeded": (
        "run_episode.return_types", "Python bool",
        "tests/test_run_episode.py::test_returns_a_list_a_float_and_a_python_bool",
        "Python bool"),
    "relabeled_transition_written_back": (
        "final.episode_unchanged", "leave it unchanged",
        "tests/test_update_replay_buffer.py::test_episode_experience_is_left_unchanged[final]",
        "changed the episode_experience it was given"),
}


def table_rows():
    """fill -> (the tests it fails, the points it loses), from course/README.md's table."""
    block = graded_tables.without_digest(graded_tables.readme_block(
        one_slip.TABLE, one_slip.README.read_text(encoding="utf-8")))
    rows = {}
    for line in block.splitlines()[2:]:
        name, _, _, tests, points = (cell.strip() for cell in line.strip("|").split(" | "))
        rows[name.strip("`")] = ([] if tests == "none" else
                                 [test.strip("`") for test in tests.split(", ")], float(points))
    return rows


def test_readme_one_slip_table_was_graded_on_the_current_inputs():
    # The grader, the reference and the fills as the table's grading read them (by digest): a
    # change to any makes this fail until python -m course.one_slip --write grades them again.
    assert graded_tables.staleness(one_slip.TABLE) is None


def test_readme_one_slip_table_has_a_row_for_every_fill():
    assert list(table_rows()) == [one_slip.CORRECT_ROW, *one_slip.FILLS]


def test_the_correct_fills_lose_nothing():
    assert table_rows()[one_slip.CORRECT_ROW] == ([], 0.0)


@pytest.mark.parametrize("name", SLIPS)
def test_one_slip_loses_only_the_test_of_its_instruction_training_included(name):
    assert table_rows()[name][0] == [SLIPS[name][0]]


@pytest.fixture(scope="module")
def graded_in_their_groups(tmp_path_factory):
    """Each slip graded on the group of the test it must fail (the table has the rest)."""
    folder = tmp_path_factory.mktemp("slips")

    def grade_slip(name):
        return fills.grade_slip_in_group(folder / name, name, SLIPS[name][0])

    with ThreadPoolExecutor(2) as pool:
        return dict(zip(SLIPS, pool.map(grade_slip, SLIPS), strict=True))


@pytest.mark.slow  # grades a group of tests per slip
@pytest.mark.parametrize("name", SLIPS)
def test_one_slip_fails_the_test_of_its_instruction_with_a_message_naming_it(
        graded_in_their_groups, name):
    failed = {test.name: test.message for test in graded_in_their_groups[name].tests
              if test.status != "passed"}
    assert list(failed) == [SLIPS[name][0]], failed
    assert SLIPS[name][1] in failed[SLIPS[name][0]]


def failures(report):
    """test id -> the first line of the failure message, from a pytest JUnit XML report."""
    found = {}
    for case in ElementTree.parse(report).iter("testcase"):
        for child in case:
            if child.tag in ("failure", "error"):
                test_id = case.get("classname", "").replace(".", "/") + ".py::" + case.get("name")
                found[test_id] = (child.get("message") or "").splitlines()[0]
    return found


@pytest.mark.slow  # runs two public test files per slip
@pytest.mark.parametrize("name", SLIPS)
def test_one_slip_fails_one_public_test_that_names_the_rule(name, tmp_path):
    workspace = tmp_path / "workspace"
    shutil.copytree(REPO, workspace, ignore=shutil.ignore_patterns(
        ".git", ".venv*", "logs", "dist", "figures", "__pycache__", ".pytest_cache", "course"))
    fill = one_slip.FILLS[name]
    for file, text in one_slip.submission({fill.todo: fill.code}).items():
        (workspace / file).write_text(text, encoding="utf-8")
    subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--junitxml=report.xml",
         "tests/test_update_replay_buffer.py", "tests/test_run_episode.py"],
        cwd=workspace, capture_output=True, text=True, timeout=300)
    found = failures(workspace / "report.xml")
    assert list(found) == [SLIPS[name][2]], found
    assert SLIPS[name][3] in found[SLIPS[name][2]]
