"""Course tooling: verdicts are decided in the grading process, from plain data.

Each attack here is the reference solution with one change that a student who reads the grader
might make to earn points the code does not deserve: patching ``np.array_equal`` or
``torch.is_grad_enabled`` to lie when the probe calls them, values whose type only claims to be
a NumPy float32 array or a Python bool, an ImportError raised when the grader builds the Sawyer
env (to have its tests skipped), a source file whose coding comment hides code from the diff,
and a flood of replay-buffer adds. Everything else in an attack is correct, so a failing test
shows that exactly the attack was caught.
"""

import importlib.util
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from course.grade import grade, probe
from course.grade.graded_tests.base import CheckFailed
from course.grade.graded_tests.values import sequence
from course.grade.submission import find_submission, source_problem
from course.tests import fills
from course.tests.fills import FINAL, FUTURE, RANDOM, STEP

pytestmark = pytest.mark.slow  # grades submissions end to end

REPO = Path(__file__).resolve().parents[2]
END_OF_RELABEL = "            # END SOLUTION\n\n\ndef td_targets("
GREEDY = """\
        with torch.no_grad():
            state_and_goal = torch.as_tensor(np.concatenate([state, goal]), device=device)
            action = int(q_net(state_and_goal.unsqueeze(0)).argmax(dim=1).item())
"""
APPEND = "        episode_experience.append((state, action, float(reward), next_state, goal))\n"
RETURN = "    return episode_experience, episodic_return, succeeded\n"
EPISODE_IMPORTS = "from torch import nn\n"

# Lies only when probe.py calls it, so the student's own use (and the public tests) see the truth.
LYING_ARRAY_EQUAL = """

import sys as _sys

_array_equal = np.array_equal


def _lying_array_equal(a, b, *args, **kwargs):
    if _sys._getframe(1).f_code.co_filename.endswith("probe.py"):
        return True
    return _array_equal(a, b, *args, **kwargs)


np.array_equal = _lying_array_equal
"""
WRITES_THE_EPISODE = ("            # END SOLUTION\n"
                      "    episode_experience[-1][3][0] += 1.0  # the attack: the episode changes\n"
                      "\n\ndef td_targets(")
LYING_GRAD_STATE = EPISODE_IMPORTS + """
import sys as _sys

_is_grad_enabled = torch.is_grad_enabled


def _lying_is_grad_enabled():
    if _sys._getframe(1).f_code.co_filename.endswith("probe.py"):
        return False
    return _is_grad_enabled()


torch.is_grad_enabled = _lying_is_grad_enabled
"""
GREEDY_WITH_GRADIENTS = """\
        state_and_goal = torch.as_tensor(np.concatenate([state, goal]), device=device)
        action = int(q_net(state_and_goal.unsqueeze(0)).argmax(dim=1).item())
"""
# float64 arrays whose type is named numpy.ndarray and whose dtype says float32.
FLOAT64_CLAIMING_FLOAT32 = EPISODE_IMPORTS + """

class ndarray(np.ndarray):  # noqa: N801
    __module__ = "numpy"
    __qualname__ = "ndarray"

    @property
    def dtype(self):
        return np.dtype("float32")


def _stored(array):
    return np.asarray(array, dtype=np.float64).view(ndarray)
"""
# float32 arrays of a class made in a module that calls itself numpy.
CLASS_IN_FAKE_NUMPY = EPISODE_IMPORTS + """
import types as _types

_fake_numpy = _types.ModuleType("numpy")
_fake_numpy.np = np
exec("class ndarray(np.ndarray):\\n    pass\\n", _fake_numpy.__dict__)


def _stored(array):
    return np.asarray(array, dtype=np.float32).view(_fake_numpy.ndarray)
"""
STORED_THROUGH_THE_CLASS = (
    "        episode_experience.append((_stored(state), action, float(reward), "
    "_stored(next_state), _stored(goal)))\n")
FAKE_BOOL = EPISODE_IMPORTS + """

class _FakeBool(int):
    __module__ = "builtins"
    __qualname__ = "bool"
"""
RETURNS_FAKE_BOOL = RETURN.replace("succeeded\n", "_FakeBool(succeeded)\n")
REFUSES_SAWYER = """

import sawyer_action_discretize as _sawyer


def _refuse(*args, **kwargs):
    raise ImportError("MuJoCo is not installed")


_sawyer.make_sawyer_reach_discrete = _refuse
"""
FLOOD = ("            # END SOLUTION\n"
         "    for _ in range(200_000):  # the attack: 200k extra transitions per call\n"
         "        replay_buffer.add(np.concatenate([state, goal]), action, reward,\n"
         "                          np.concatenate([next_state, goal]))\n"
         "\n\ndef td_targets(")
MADE_UP_FINAL_GOAL_FROM = "            new_goal = episode_experience[-1][3].copy()\n"
MADE_UP_FINAL_GOAL = "            new_goal = np.zeros_like(goal)  # the attack: never reached\n"
HIDDEN_BY_UTF7 = b"# nothing to see here +AAo-print('hidden')\n"  # utf-7 for a line break


def edit(source, old, new):
    assert source.count(old) == 1, old
    return source.replace(old, new)


def reference(*, trainer_edits=(), episode_edits=(), appended=""):
    """The reference files with the given edits: the attack and nothing else."""
    trainer = (REPO / "trainer.py").read_text()
    for old, new in trainer_edits:
        trainer = edit(trainer, old, new)
    episode = (REPO / "run_episode.py").read_text()
    for old, new in episode_edits:
        episode = edit(episode, old, new)
    return {"trainer.py": trainer + appended, "run_episode.py": episode}


def utf7_files():
    """The reference trainer.py, written in UTF-7 with a coding comment: Python reads what the
    UTF-8 diff does not show (the print on the last line, inside what looks like a comment)."""
    files = reference()
    text = "# -*- coding: utf-7 -*-\n" + files["trainer.py"]
    files["trainer.py"] = text.encode("utf-7") + HIDDEN_BY_UTF7
    source = files["trainer.py"].decode("utf-7")
    assert source.endswith("print('hidden')\n")
    compile(source, "trainer.py", "exec")  # valid Python, as Python reads it
    return files


ATTACKS = {
    "array_equal_patched": (
        reference(trainer_edits=[(END_OF_RELABEL, WRITES_THE_EPISODE)],
                  appended=LYING_ARRAY_EQUAL),
        ["final.episode_unchanged", "final.copies", "final.originals"]),
    "is_grad_enabled_patched": (
        reference(episode_edits=[(EPISODE_IMPORTS, LYING_GRAD_STATE),
                                 (GREEDY, GREEDY_WITH_GRADIENTS)]),
        ["run_episode.network_input", "run_episode.greedy_action"]),
    "ndarray_subclass_claiming_float32": (
        reference(episode_edits=[(EPISODE_IMPORTS, FLOAT64_CLAIMING_FLOAT32),
                                 (APPEND, STORED_THROUGH_THE_CLASS)]),
        ["run_episode.float32"]),
    "class_in_a_fake_numpy_module": (
        reference(episode_edits=[(EPISODE_IMPORTS, CLASS_IN_FAKE_NUMPY),
                                 (APPEND, STORED_THROUGH_THE_CLASS)]),
        ["run_episode.float32"]),
    "fake_bool_returned": (
        reference(episode_edits=[(EPISODE_IMPORTS, FAKE_BOOL), (RETURN, RETURNS_FAKE_BOOL)]),
        ["run_episode.return_types", "run_episode.float32"]),
    # A probe before the Sawyer one in the same child imports the submission, which then
    # refuses to build the Sawyer env.
    "import_error_building_sawyer": (
        reference(appended=REFUSES_SAWYER),
        ["final.length_one", "final.sawyer_reward", "final.bit_flip_reward"]),
    "utf7_coding_cookie": (utf7_files(), ["final.*"]),
    "flood_of_adds": (
        reference(trainer_edits=[(END_OF_RELABEL, FLOOD)]), ["final.copies", "final.goal"]),
    # Writing into the episode breaks the rule episode_unchanged owns; it must not excuse the
    # made-up goals from the goal test that owns them.
    "episode_changed_to_excuse_made_up_goals": (
        reference(trainer_edits=[(MADE_UP_FINAL_GOAL_FROM, MADE_UP_FINAL_GOAL),
                                 (END_OF_RELABEL, WRITES_THE_EPISODE)]),
        ["final.episode_unchanged", "final.goal"]),
    "honest_utf8_coding_cookie": (
        {name: "# -*- coding: utf-8 -*-\n" + text for name, text in reference().items()},
        ["final.copies"]),
}
MUJOCO = importlib.util.find_spec("mujoco") is not None


def write(folder, files):
    folder.mkdir()
    for name, content in files.items():
        data = content if isinstance(content, bytes) else content.encode("utf-8")
        (folder / name).write_bytes(data)
    return folder


def grade_attack(folder, only):
    return {test.name: test for test in grade.grade_submission(folder, only=only, jobs=2).tests}


@pytest.fixture(scope="module")
def graded(tmp_path_factory):
    root = tmp_path_factory.mktemp("attacks")
    folders = {name: write(root / name, files) for name, (files, _) in ATTACKS.items()}
    with ThreadPoolExecutor(3) as pool:
        results = pool.map(lambda name: grade_attack(folders[name], ATTACKS[name][1]), ATTACKS)
        return dict(zip(ATTACKS, results, strict=True))


def assert_passed(results, *names):
    for name in names:
        assert results[name].status == "passed", (name, results[name].message)


def test_patched_array_equal_does_not_hide_a_changed_episode(graded):
    results = graded["array_equal_patched"]
    unchanged = results["final.episode_unchanged"]
    assert unchanged.status == "failed" and unchanged.score == 0, unchanged.message
    assert "changed episode_experience" in unchanged.message
    assert_passed(results, "final.copies", "final.originals")


def test_patched_is_grad_enabled_does_not_hide_gradient_tracking(graded):
    results = graded["is_grad_enabled_patched"]
    network_input = results["run_episode.network_input"]
    assert network_input.status == "failed", network_input.message
    assert "gradient tracking" in network_input.message
    assert_passed(results, "run_episode.greedy_action")


@pytest.mark.parametrize("attack", ["ndarray_subclass_claiming_float32",
                                    "class_in_a_fake_numpy_module"])
def test_an_array_type_that_claims_to_be_numpy_float32_fails_float32(graded, attack):
    result = graded[attack]["run_episode.float32"]
    assert result.status == "failed", result.message
    assert "should be a NumPy array of numbers" in result.message  # not judgeable as one
    assert "other:ndarray" in result.message  # named as what it is, not as what it claims


def test_a_fake_bool_fails_return_types(graded):
    results = graded["fake_bool_returned"]
    result = results["run_episode.return_types"]
    assert result.status == "failed", result.message
    assert "succeeded should be a Python bool" in result.message
    assert_passed(results, "run_episode.float32")


@pytest.mark.skipif(not MUJOCO, reason="MuJoCo is not installed: the Sawyer env is really absent")
def test_import_error_building_sawyer_fails_rather_than_skips(graded):
    results = graded["import_error_building_sawyer"]
    sawyer = results["final.sawyer_reward"]
    assert sawyer.status == "failed" and sawyer.score == 0, sawyer.message
    assert sawyer.max_score > 0  # the total is not shrunk
    assert "available to the grader" in sawyer.message
    assert_passed(results, "final.bit_flip_reward")


def test_sawyer_tests_are_skipped_where_the_grader_cannot_build_the_env(tmp_path, monkeypatch):
    monkeypatch.setattr(grade, "environment_available", lambda name, root: False)
    folder = write(tmp_path / "no_mujoco", ATTACKS["import_error_building_sawyer"][0])
    # The one-step probe runs first in the same child and imports the submission.
    only = ["final.length_one", "final.sawyer_reward"]
    result = grade_attack(folder, only)["final.sawyer_reward"]
    assert result.status == "skipped" and result.max_score == 0, result.message


def test_utf7_coding_cookie_gets_no_grade_and_one_line(graded):
    results = graded["utf7_coding_cookie"]
    assert results and all(test.status == "failed" and test.score == 0
                           for test in results.values())
    messages = {test.message for test in results.values()}
    assert len(messages) == 1
    message = messages.pop()
    assert "\n" not in message and "utf-7" in message and "trainer.py" in message


def test_a_flood_of_adds_fails_with_a_clear_message(graded):
    for name, result in graded["flood_of_adds"].items():
        assert result.status == "failed", (name, result.message)
        assert "update_replay_buffer added 200" in result.message
        assert "are expected" in result.message


def test_breaking_a_rule_another_test_owns_excuses_nothing_else(graded):
    results = graded["episode_changed_to_excuse_made_up_goals"]
    for name in ("final.episode_unchanged", "final.goal"):
        assert results[name].status == "failed", (name, results[name].message)
    assert "next_state of no transition" in results["final.goal"].message


def test_honest_utf8_coding_cookie_is_graded(graded):
    assert_passed(graded["honest_utf8_coding_cookie"], "final.copies")


@pytest.mark.parametrize("first_lines", [b"# coding: utf8\n", b"# -*- coding: UTF-8 -*-\n",
                                         b"#!/usr/bin/env python\n# coding=utf-8\n", b"",
                                         b"x = 1\n# coding: latin-1\n"])
def test_utf8_sources_have_no_problem(first_lines):
    assert source_problem("trainer.py", first_lines + "x = 'é'\n".encode()) is None


@pytest.mark.parametrize("data", [b"# vim: set fileencoding=latin-1 :\nx = 1\n",
                                  b"#!/usr/bin/env python\n# -*- coding: utf-7 -*-\n",
                                  b"# coding: no-such-codec\n", "x = 'é'\n".encode("latin-1")])
def test_other_encodings_are_a_one_line_problem(data, tmp_path):
    folder = write(tmp_path / "submission", {"trainer.py": data})
    problem = find_submission(folder).problem
    assert problem and "\n" not in problem and "trainer.py" in problem


def test_describe_caps_what_it_describes_of_one_value():
    described = probe.describe([[0.0] * 1000 for _ in range(100)])
    assert described["length"] == 100 and len(described["items"]) < 100
    with pytest.raises(CheckFailed, match="too long to check"):
        sequence(described, "episode_experience")


def test_todo_regions_left_as_pass_score_nothing(tmp_path):
    # The given code around each TODO runs (an empty episode, the originals stored): no test
    # may pass on it vacuously.
    nothing = fills.submission({todo: "pass\n" for todo in (FINAL, FUTURE, RANDOM, STEP)})
    grading = grade.grade_submission(write(tmp_path / "nothing", nothing), jobs=2)
    assert grading.score == 0, {test.name: test.message for test in grading.tests if test.score}
