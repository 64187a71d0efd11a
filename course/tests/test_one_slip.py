"""Course tooling: one slip costs points once.

Each submission here is the reference with one slip of form, against one instruction of the
handout, in episodes that are otherwise right. It must fail exactly one graded test (the one of
that instruction, whose message names it) and keep every other point, training included; and the
public tests that fail must be exactly that instruction's, with an assertion message naming it.
"""

import shutil
import subprocess
import sys
import xml.etree.ElementTree as ElementTree
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from course import grade

REPO = Path(__file__).resolve().parents[2]

GREEDY = """\
        with torch.no_grad():
            state_and_goal = torch.as_tensor(np.concatenate([state, goal]), device=device)
            action = int(q_net(state_and_goal.unsqueeze(0)).argmax(dim=1).item())
"""
NEXT_STATE = 'next_state = np.asarray(next_observation["observation"], dtype=np.float32)'
SUCCESS = 'succeeded = succeeded or bool(info["successful_this_state"])'
FINAL_ADD = """\
                np.concatenate([next_state, new_goal]),
            )
            # END SOLUTION
        elif her_type == HERType.FUTURE:"""

# name -> (file, reference text, text with the slip, the graded test, words of its message,
#          the public test that fails, words of its assertion message)
SLIPS = {
    "gradient_tracking_on": (
        "run_episode.py", GREEDY,
        "        state_and_goal = torch.as_tensor(np.concatenate([state, goal]), device=device)\n"
        "        action = int(q_net(state_and_goal.unsqueeze(0)).argmax(dim=1).item())\n",
        "run_episode.network_input", "torch.no_grad()",
        "tests/test_run_episode.py::test_network_sees_one_float32_row_without_gradient_tracking",
        "torch.no_grad()"),
    "float64_observation_kept": (  # the network's input is made float32, the arrays are not
        "run_episode.py", GREEDY + "\n        next_observation, reward, terminated, truncated, "
                                   "info = env.step(action)\n        " + NEXT_STATE,
        GREEDY.replace("goal]), device", "goal]), dtype=torch.float32, device")
        + "\n        next_observation, reward, terminated, truncated, info = env.step(action)\n"
          '        next_state = next_observation["observation"]',
        "run_episode.float32", "NumPy float32 array",
        "tests/test_run_episode.py::test_transition_arrays_are_float32", "float32 arrays"),
    "numpy_bool_succeeded": (
        "run_episode.py", SUCCESS,
        'succeeded = np.logical_or(succeeded, info["successful_this_state"])',
        "run_episode.return_types", "Python bool",
        "tests/test_run_episode.py::test_returns_a_list_a_float_and_a_python_bool",
        "Python bool"),
    "relabeled_transition_written_back": (  # 'final' stores right, then edits the episode
        "trainer.py", FINAL_ADD,
        FINAL_ADD.replace("            )\n",
                          "            )\n            episode_experience[t] = "
                          "(state, action, new_reward, next_state, new_goal)\n", 1),
        "final.episode_unchanged", "leave it unchanged",
        "tests/test_update_replay_buffer.py::test_episode_experience_is_left_unchanged[final]",
        "must leave episode_experience unchanged"),
}


def slipped_files(name):
    file, old, new = SLIPS[name][:3]
    files = {f: (REPO / f).read_text() for f in ("trainer.py", "run_episode.py")}
    assert files[file].count(old) == 1, f"{name}: the reference text is not found exactly once"
    files[file] = files[file].replace(old, new)
    return files


@pytest.fixture(scope="module")
def submissions(tmp_path_factory):
    root = tmp_path_factory.mktemp("slips")
    for name in SLIPS:
        (root / name).mkdir()
        for file, text in slipped_files(name).items():
            (root / name / file).write_text(text)
    return {name: root / name for name in SLIPS}


@pytest.fixture(scope="module")
def graded(submissions):
    with ThreadPoolExecutor(2) as pool:
        results = pool.map(lambda name: grade.grade_submission(submissions[name], jobs=1), SLIPS)
        return dict(zip(SLIPS, results, strict=True))


@pytest.mark.parametrize("name", SLIPS)
def test_one_slip_fails_exactly_the_test_of_its_instruction(graded, name):
    failed = {test.name: test.message for test in graded[name].tests if test.status != "passed"}
    assert list(failed) == [SLIPS[name][3]], failed
    assert SLIPS[name][4] in failed[SLIPS[name][3]]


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
def test_one_slip_fails_one_public_test_that_names_the_rule(submissions, name, tmp_path):
    workspace = tmp_path / "workspace"
    shutil.copytree(REPO, workspace, ignore=shutil.ignore_patterns(
        ".git", ".venv*", "logs", "dist", "figures", "__pycache__", ".pytest_cache", "course"))
    for file in ("trainer.py", "run_episode.py"):
        shutil.copy(submissions[name] / file, workspace / file)
    subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--junitxml=report.xml",
         "tests/test_update_replay_buffer.py", "tests/test_run_episode.py"],
        cwd=workspace, capture_output=True, text=True, timeout=300)
    found = failures(workspace / "report.xml")
    assert list(found) == [SLIPS[name][5]], found
    assert SLIPS[name][6] in found[SLIPS[name][5]]
