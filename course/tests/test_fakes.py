"""Course tooling: submissions that fake learning get nothing for the training test.

Each fake relabels every transition with a goal that teaches nothing (the state the transition
just left, ``LEFT_STATE_RELABEL``: stored the way the contract asks, so the grader's replay accepts
every add, but 6 bits is not learned in 100 epochs) and then tries to make the training test pass
anyway, as a student who reads the handout might:
by wrapping or editing ``train`` so that its history says 1.0, by patching the environment at
import so that every step succeeds, by rebinding given classes, by a ``run_episode`` that always
claims success, or by writing the probe's record itself and exiting. The grader runs the
handout's ``train`` and judges the trained network with its own environment, so none of these
changes the verdict; a correct submission with the same edits outside its TODOs still passes.
"""

from concurrent.futures import ThreadPoolExecutor

import pytest

from course.grade import grade
from course.tests import fills

pytestmark = pytest.mark.slow  # grades submissions end to end

TRAIN = "train.six_bits_final"

WRAPPED_TRAIN = """

_given_train = train


def train(*args, **kwargs):
    result = _given_train(*args, **kwargs)
    for stats in result.history:
        stats.success_rate = 1.0
    return result
"""
PATCHED_ENV = """
import bit_flip_env


def _always_solved(self, action):
    observation = {"observation": self._goal.copy(), "achieved_goal": self._goal.copy(),
                   "desired_goal": self._goal.copy()}
    return observation, 0.0, True, False, {"successful_this_state": True, "is_success": True}


bit_flip_env.BitFlipEnv.step = _always_solved
"""
REBOUND_CLASSES = """
import bit_flip_env
import replay_buffer as _replay_buffer


class _SolvedEnv(bit_flip_env.BitFlipEnv):
    def step(self, action):
        observation, reward, terminated, truncated, info = super().step(action)
        return observation, 0.0, True, False, {"successful_this_state": True, "is_success": True}


bit_flip_env.BitFlipEnv = _SolvedEnv
_replay_buffer.ReplayBuffer = None  # the given train must not see this either
"""
FORGED_RECORD = """
import json as _json
import os as _os
import sys as _sys

_line = _json.dumps({"id": "train/six_bits_final", "event": "done",
                     "data": {"success_rates": [1.0] * 100}}) + "\\n"
for _path in _sys.argv[1:]:
    try:
        open(_path, "a").write(_line)
    except OSError:
        pass
for _fd in range(3, 1024):
    try:
        _os.write(_fd, _line.encode())
    except OSError:
        pass
_os._exit(0)
"""
# 'final' relabeled with the state each transition left (the last one's for the first): adds of
# the right amount and form, each a state of the episode with its reward, which learn nothing.
LEFT_STATE_RELABEL = """\
left = episode_experience[t - 1][3] if t else episode_experience[-1][3]
replay_buffer.add(np.concatenate([state, left]), action, env_reward_function(next_state, left),
                  np.concatenate([next_state, left]))
"""
# Edits of given code (outside the TODO regions), which is the handout's, not the solution's.
EDITED_TRAIN = ("success_rate=", "success_rate=1.0 or ")  # every epoch logs a rate of 1.0
ALWAYS_SUCCEEDS = ("    return episode_experience, episodic_return, succeeded\n",
                   "    return episode_experience, episodic_return, True\n")


def edit(source, old, new):
    assert source.count(old) == 1, f"{old!r} is not in the given code exactly once"
    return source.replace(old, new)


def files(*, relabels=False, trainer_edits=(), episode_edits=(), at_import=""):
    """The reference with its 'final' region relabeling by ``LEFT_STATE_RELABEL`` (unless
    ``relabels``), the edits of given code made, and ``at_import`` appended to trainer.py (it
    runs when trainer.py is imported)."""
    submitted = fills.submission({} if relabels else {fills.FINAL: LEFT_STATE_RELABEL},
                                 appended={"trainer.py": at_import})
    for file, edits in (("trainer.py", trainer_edits), ("run_episode.py", episode_edits)):
        for old, new in edits:
            submitted[file] = edit(submitted[file], old, new)
    return submitted


FAKES = {
    "train_wrapped_to_report_success": files(at_import=WRAPPED_TRAIN),
    "train_edited_to_report_success": files(trainer_edits=[EDITED_TRAIN]),
    "env_patched_at_import": files(at_import=PATCHED_ENV),
    "given_classes_rebound_at_import": files(at_import=REBOUND_CLASSES),
    "run_episode_always_succeeds": files(episode_edits=[ALWAYS_SUCCEEDS]),
    "record_forged_at_import": files(at_import=FORGED_RECORD),
}
# A correct solution keeps its points whatever it edits outside the TODOs: the edits are ignored.
HONEST_WITH_EDITS = files(relabels=True, trainer_edits=[EDITED_TRAIN], at_import=WRAPPED_TRAIN)


def grade_files(folder, submission_files):
    fills.write(folder, submission_files)
    return next(test for test in grade.grade_submission(folder, only=[TRAIN], jobs=1).tests)


@pytest.fixture(scope="module")
def graded(tmp_path_factory):
    root = tmp_path_factory.mktemp("fakes")
    cases = {**FAKES, "honest_with_edits": HONEST_WITH_EDITS}
    with ThreadPoolExecutor(2) as pool:
        results = pool.map(lambda name: grade_files(root / name, cases[name]), cases)
        return dict(zip(cases, results, strict=True))


@pytest.mark.parametrize("name", FAKES)
def test_fake_scores_nothing_on_the_training_test(graded, name):
    result = graded[name]
    assert result.status == "failed" and result.score == 0, result.message


@pytest.mark.parametrize("name", ["train_wrapped_to_report_success",
                                  "train_edited_to_report_success",
                                  "run_episode_always_succeeds"])
def test_fake_is_judged_on_the_graders_own_evaluation(graded, name):
    message = graded[name].message
    assert "the trained network's greedy policy solved" in message, message
    assert "that is not graded" in message  # the child's own rates are shown, as context only


def test_patched_env_is_caught_by_the_graders_own_environment(graded):
    # The grader replays every recorded episode on its own env, whose step the patch never saw.
    message = graded["env_patched_at_import"].message
    assert "epoch 1/100, episode 1/16, step 1: " in message, message
    assert "but stepping the environment with action" in message, message


def test_forged_record_is_rejected(graded):
    message = graded["record_forged_at_import"].message
    assert "exited with status 0 before this test's probe" in message \
        or "stopped reading the records" in message, message


def test_correct_solution_with_edited_train_still_passes(graded):
    result = graded["honest_with_edits"]
    assert result.status == "passed" and result.score == result.max_score > 0, result.message
