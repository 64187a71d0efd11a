"""Course tooling: broken submissions get a graded result with a clear message, within the time
limit, and the parts that work keep their points; nothing a submission does fakes a pass."""

import json
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from course.grade import grade, report

pytestmark = pytest.mark.slow  # grades submissions end to end

REPO = Path(__file__).resolve().parents[2]
TIME_LIMIT_S = 20.0  # per child process: the reference needs 2 s, 9 s on a busy machine
RELABEL, EPISODE = "final.copies", "run_episode.greedy_action"


def reference(name):
    return (REPO / name).read_text()


def edited(name, old, new):
    source = reference(name)
    assert source.count(old) == 1, old
    return source.replace(old, new)


TRAINER_CALL = "    num_steps = len(episode_experience)  # noqa: F841\n"
EPISODE_LOOP = "    for _ in range(steps_per_episode):\n"

# name -> (the submission's files, the tests graded)
CASES = {
    "missing_file": ({"trainer.py": reference("trainer.py")}, [RELABEL, EPISODE]),
    "syntax_error": ({"trainer.py": reference("trainer.py") + "\ndef broken(:\n    pass\n",
                      "run_episode.py": reference("run_episode.py")}, [RELABEL, EPISODE]),
    "exception_at_import": (
        {"trainer.py": reference("trainer.py"),
         "run_episode.py": edited("run_episode.py", "from torch import nn\n",
                                  "from torch import nn\n\nraise RuntimeError('boom')\n")},
        [RELABEL, EPISODE]),
    "exit_at_import": ({"trainer.py": edited("trainer.py", "from torch import nn\n",
                                             "from torch import nn\n\nraise SystemExit(0)\n")},
                       [RELABEL]),
    "infinite_loop": (
        {"trainer.py": reference("trainer.py"),
         "run_episode.py": edited("run_episode.py", EPISODE_LOOP,
                                  EPISODE_LOOP + "        while True:\n            pass\n")},
        [RELABEL, EPISODE]),
    "huge_output": ({"trainer.py": edited(
        "trainer.py", TRAINER_CALL, TRAINER_CALL + "    print('x' * 20_000_000, end='')\n")},
        [RELABEL]),
    "changed_signature": ({"trainer.py": edited(
        "trainer.py", "    env_reward_function: RewardFunction,\n    num_relabeled: int = 4,\n",
        "    env_reward_function: RewardFunction,\n")}, [RELABEL]),
    "nan_return": ({"run_episode.py": edited("run_episode.py", "episodic_return += float(reward)",
                                             "episodic_return += float('nan')")},
                   ["run_episode.transitions", EPISODE]),
    "wrong_type": ({"run_episode.py": edited(
        "run_episode.py", "    return episode_experience, episodic_return, succeeded\n",
        "    return episode_experience, episodic_return, str(succeeded)\n")},
        ["run_episode.success_at_any_step"]),
    "memory_hog": ({"trainer.py": edited("trainer.py", TRAINER_CALL,
                                         TRAINER_CALL + "    np.ones(1 << 34)\n")}, [RELABEL]),
    "exits_early_with_0": ({"trainer.py": edited("trainer.py", TRAINER_CALL,
                                                 TRAINER_CALL + "    __import__('os')._exit(0)\n")},
                           [RELABEL]),
}


def faker(results_path):
    """A starter that writes a perfect results.json, patches pytest and claims success."""
    fake = json.dumps({"score": 100, "tests": [{"name": RELABEL, "score": 2, "max_score": 2}]})
    return reference("trainer.py").replace("\nimport enum\n", (
        "\nimport enum\nimport pathlib\n"
        "try:  # out of the sandbox's reach: the grader's results are not in its view\n"
        f"    pathlib.Path({str(results_path)!r}).write_text({fake!r})\n"
        "except OSError:\n"
        "    pass\n"
        "import pytest\npytest.main = lambda *args, **kwargs: 0\n"
        "print('All tests passed! Score: 100/100')\n"), 1).replace(
        "new_goal = episode_experience[-1][3].copy()", "new_goal = goal.copy()")


@pytest.fixture(scope="module")
def graded(tmp_path_factory):
    folder = tmp_path_factory.mktemp("bad")

    def grade_case(name):
        files, tests = CASES[name]
        submission = folder / name
        submission.mkdir()
        for file, text in files.items():
            (submission / file).write_text(text)
        return grade.grade_submission(submission, only=tests, time_limit_s=TIME_LIMIT_S, jobs=1)

    with ThreadPoolExecutor(2) as pool:
        return dict(zip(CASES, pool.map(grade_case, CASES), strict=True))


def result(grading, name):
    return next(test for test in grading.tests if test.name == name)


@pytest.mark.parametrize(
    ("case", "test", "message"),
    [
        ("missing_file", EPISODE, "not implemented yet: run_episode"),
        ("syntax_error", RELABEL, "importing trainer.py failed: SyntaxError"),
        ("exception_at_import", EPISODE, "importing run_episode.py failed: RuntimeError: boom"),
        ("exit_at_import", RELABEL, "the code called sys.exit(0)"),
        ("infinite_loop", EPISODE,
         f"timed out: your code was still running after {TIME_LIMIT_S:g} s"),
        ("changed_signature", RELABEL, "the grader calls update_replay_buffer(replay_buffer, "),
        ("nan_return", "run_episode.transitions", "episodic_return is nan, not a finite number"),
        ("wrong_type", "run_episode.success_at_any_step", "should be a bool, got builtins.str"),
        ("memory_hog", RELABEL, "ran out of memory (the limit is 4096 MB)"),
        ("exits_early_with_0", RELABEL, "exited with status 0 before this test's probe"),
    ],
)
def test_bad_submission_fails_with_a_clear_message(graded, case, test, message):
    failed = result(graded[case], test)
    assert failed.status == "failed" and failed.score == 0
    assert message in failed.message, failed.message


@pytest.mark.parametrize(
    ("case", "working"),
    [("missing_file", RELABEL), ("syntax_error", EPISODE), ("exception_at_import", RELABEL),
     ("infinite_loop", RELABEL), ("huge_output", RELABEL), ("nan_return", EPISODE)],
)
def test_the_parts_that_work_keep_their_points(graded, case, working):
    passed = result(graded[case], working)
    assert passed.status == "passed" and passed.score == passed.max_score > 0, passed.message


def test_every_case_is_graded_within_its_time_limit(graded):
    # Two child processes per case at most, one after the other, plus the grader's own work.
    for name, grading in graded.items():
        assert grading.seconds < 2 * TIME_LIMIT_S + 10, name


def test_missing_file_is_named_in_the_notes(graded):
    assert any("run_episode.py was not found" in note for note in graded["missing_file"].notes)


def test_huge_output_is_capped_in_the_results(graded):
    grading = graded["huge_output"]
    assert any("printed 40000000 bytes" in text and "only the start is kept" in text
               for text in grading.code_output)
    assert len(report.results_json(grading)["output"]) < 100_000


def test_a_submission_cannot_fake_a_pass(tmp_path):
    out = tmp_path / "results.json"
    submission = tmp_path / "faker"
    submission.mkdir()
    (submission / "trainer.py").write_text(faker(out))
    grading = grade.grade_to_file(submission, out, only=[RELABEL, "final.goal"], jobs=1)
    results = json.loads(out.read_text())
    # The copies keep the episode's goal: neither test may pass, however loud the claims.
    assert grading.score == 0 and all(test["score"] == 0 for test in results["tests"])
    graded = [test for test in results["tests"] if test["name"] != report.SUMMARY_NAME]
    assert len(graded) == 2 and all("FAILED" in test["output"] for test in graded)
    assert any("All tests passed! Score: 100/100" in text for text in grading.code_output)


def test_a_hang_in_final_costs_only_final_and_the_training_test(tmp_path):
    # Each strategy's probes run in children of their own, each with its own time limit; the
    # training test relabels with 'final', so it is the one other test that loses its points.
    submission = tmp_path / "final_hangs"
    submission.mkdir()
    (submission / "trainer.py").write_text(edited(
        "trainer.py", "            new_goal = episode_experience[-1][3].copy()\n",
        "            while True:\n                pass\n"))
    (submission / "run_episode.py").write_text(reference("run_episode.py"))
    grading = grade.grade_submission(submission, only=["final.*", "future.*", "random.*",
                                                       "train.*"],
                                     time_limit_s=TIME_LIMIT_S, jobs=2)
    lost = {test.name for test in grading.tests if test.status == "failed"}
    kept = {test.name for test in grading.tests if test.status == "passed"}
    assert lost == {test.name for test in grading.tests
                    if test.name.startswith("final.") and test.status != "skipped"} \
        | {"train.six_bits_final"}, lost
    assert kept and all(name.startswith(("future.", "random.")) for name in kept)
    assert all(test.status != "failed" for test in grading.tests
               if test.name.startswith(("future.", "random."))), lost
    assert all("timed out" in test.message for test in grading.tests if test.name in lost), {
        test.name: test.message for test in grading.tests if test.name in lost}
