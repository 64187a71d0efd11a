"""Course tooling: the graded tests catch plausible student bugs.

Each mutant is the reference with one bug a student might write; it must lose the points of the
named graded test. Mutants are graded on that test's group only, two at a time. (One array reused
for every relabeled copy is no bug: ``replay_buffer.add`` copies; see test_alternatives.py.)
"""

from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from course import grade
from course.graded_tests import build_suite

REPO = Path(__file__).resolve().parents[2]

FINAL_RELABEL = """\
            new_goal = episode_experience[-1][3].copy()
            new_reward = env_reward_function(next_state, new_goal)
            replay_buffer.add(
                np.concatenate([state, new_goal]),
                action,
                new_reward,
                np.concatenate([next_state, new_goal]),
            )
"""
GREEDY = """\
        with torch.no_grad():
            state_and_goal = torch.as_tensor(np.concatenate([state, goal]), device=device)
            action = int(q_net(state_and_goal.unsqueeze(0)).argmax(dim=1).item())
"""
NEXT_STATE = """\
        next_observation, reward, terminated, truncated, info = env.step(action)
        next_state = np.asarray(next_observation["observation"], dtype=np.float32)
"""

# name -> (file, reference text, buggy text, the graded test that must fail)
MUTANTS = {
    "future_from_t_plus_1": (
        "trainer.py", "future_index = np.random.randint(t, num_steps)",
        "future_index = np.random.randint(t + 1, num_steps) if t + 1 < num_steps else t",
        "future.coverage"),
    "future_from_the_past": (
        "trainer.py", "future_index = np.random.randint(t, num_steps)",
        "future_index = np.random.randint(0, t + 1)", "future.goal"),
    "random_limited_to_the_future": (
        "trainer.py", "random_index = np.random.randint(0, num_steps)",
        "random_index = np.random.randint(t, num_steps)", "random.coverage"),
    "reward_on_state": (
        "trainer.py", FINAL_RELABEL,
        FINAL_RELABEL.replace("env_reward_function(next_state,", "env_reward_function(state,"),
        "final.reward"),
    "goal_taken_from_state": (
        "trainer.py", "new_goal = episode_experience[future_index][3].copy()",
        "new_goal = episode_experience[future_index][0].copy()", "future.goal"),
    "final_uses_the_wrong_transition": (
        "trainer.py", "new_goal = episode_experience[-1][3].copy()",
        "new_goal = episode_experience[-1][0].copy()", "final.goal"),
    "several_copies_for_final": (
        "trainer.py", FINAL_RELABEL,
        "            for _ in range(num_relabeled):\n"
        + "".join("    " + line + "\n" for line in FINAL_RELABEL.splitlines()), "final.copies"),
    "goal_relabeled_in_place": (  # a missing copy: writes into the episode's goal array
        "trainer.py", FINAL_RELABEL,
        "            goal[:] = episode_experience[-1][3]\n"
        "            replay_buffer.add(np.concatenate([state, goal]), action,\n"
        "                              env_reward_function(next_state, goal),\n"
        "                              np.concatenate([next_state, goal]))\n",
        "final.originals"),
    "success_only_at_the_last_step": (
        "run_episode.py", 'succeeded = succeeded or bool(info["successful_this_state"])',
        'succeeded = bool(info["successful_this_state"])', "run_episode.success_at_any_step"),
    "epsilon_greedy_action": (
        "run_episode.py", GREEDY,
        GREEDY + "        if np.random.rand() < 0.2:  # explore a little\n"
                 "            action = int(env.action_space.sample())\n",
        "run_episode.greedy_action"),
    "arrays_not_float32": (  # only the network's input is made float32
        "run_episode.py", GREEDY + "\n" + NEXT_STATE,
        GREEDY.replace("goal]), device", "goal]), dtype=torch.float32, device") + "\n"
        + NEXT_STATE.replace(", dtype=np.float32)", ")"), "run_episode.float32"),
    "ignores_truncated": (
        "run_episode.py", "        if terminated or truncated:\n",
        "        if terminated:\n", "run_episode.stops_when_truncated"),
    "state_updated_in_place": (  # a missing copy: every transition holds the same state array
        "run_episode.py", "        state = next_state\n", "        state[:] = next_state\n",
        "run_episode.transitions"),
    "gradient_tracking_on": (
        "run_episode.py", GREEDY,
        "        state_and_goal = torch.as_tensor(np.concatenate([state, goal]), device=device)\n"
        "        action = int(q_net(state_and_goal.unsqueeze(0)).argmax(dim=1).item())\n",
        "run_episode.network_input"),
}


def mutant_source(name):
    file, old, new, _ = MUTANTS[name]
    source = (REPO / file).read_text()
    assert source.count(old) == 1, f"{name}: the reference text is not found exactly once"
    return file, source.replace(old, new)


@pytest.fixture(scope="module")
def graded(tmp_path_factory):
    groups = {test.name: test.group for test in build_suite()[1]}
    folder = tmp_path_factory.mktemp("mutants")

    def grade_mutant(name):
        file, source = mutant_source(name)
        submission = folder / name
        submission.mkdir()
        for student_file in ("trainer.py", "run_episode.py"):
            text = source if student_file == file else (REPO / student_file).read_text()
            (submission / student_file).write_text(text)
        failing = MUTANTS[name][3]
        group_tests = [test for test, group in groups.items() if group == groups[failing]]
        return grade.grade_submission(submission, only=group_tests, jobs=1)

    with ThreadPoolExecutor(2) as pool:
        return dict(zip(MUTANTS, pool.map(grade_mutant, MUTANTS), strict=True))


@pytest.mark.parametrize("name", MUTANTS)
def test_mutant_loses_the_points_of_its_named_test(graded, name):
    results = {test.name: test for test in graded[name].tests}
    failing = results[MUTANTS[name][3]]
    assert failing.status == "failed" and failing.score == 0, failing
    assert failing.max_score > 0
    # One bug, not a broken file: other tests of the same group still pass.
    assert any(test.status == "passed" for test in results.values()), \
        {test.name: test.message for test in results.values()}
