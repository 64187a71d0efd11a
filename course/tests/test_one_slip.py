"""Course tooling: one slip costs points once, and course/README.md's one-slip table is current.

Every fill of course/docs/one_slip.py (one TODO region filled with one slip, the reference
elsewhere) and the correct fills together are graded on every test, once for this module: minutes,
since each submission is trained. The README's generated table must be what that grading gives now.
Four slips of form, each against one instruction of the handout, must fail exactly the graded test
of that instruction (whose message names it) and keep every other point, training included; and the
public tests that fail must be exactly that instruction's, with a message naming it.
"""

import shutil
import subprocess
import sys
import xml.etree.ElementTree as ElementTree
from pathlib import Path

import pytest

from course.docs import one_slip

pytestmark = pytest.mark.slow  # grades submissions end to end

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


@pytest.fixture(scope="module")
def submissions(tmp_path_factory):
    return tmp_path_factory.mktemp("slips")


@pytest.fixture(scope="module")
def graded(submissions):
    return one_slip.grade_all(one_slip.fill_submissions(), submissions)


def test_readme_one_slip_table_is_what_grading_the_fills_gives_now(graded):
    readme = one_slip.readme_table(one_slip.README.read_text(encoding="utf-8"))
    now = one_slip.table(graded)
    differ = {row.split(" | ")[0].strip("| `") for row in set(now.splitlines())
              - set(readme.splitlines())}
    # What the grader said on the rows that changed: a slip's new verdict, or a machine fault.
    said = {name: {test.name: test.message[:300] for test in graded[name].tests
                   if test.status == "failed"} for name in differ}
    assert readme == now, f"run python -m course.one_slip --write; the rows now: {said}"


def test_the_correct_fills_lose_nothing(graded):
    grading = graded[one_slip.CORRECT_ROW]
    assert grading.score == grading.max_score > 0, \
        {test.name: test.message for test in grading.tests if test.status != "passed"}


@pytest.mark.parametrize("name", SLIPS)
def test_one_slip_fails_exactly_the_test_of_its_instruction(graded, name):
    failed = {test.name: test.message for test in graded[name].tests if test.status != "passed"}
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
