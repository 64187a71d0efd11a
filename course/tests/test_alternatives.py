"""Course tooling: other correct solutions get full marks, whatever their style or randomness.

The graded tests must not reward the reference's way of writing the code: each solution here is
correct but differs from it (the standard library's ``random``, a NumPy ``Generator``, all k
indices drawn at once, another way to build the observations, one scratch array reused for every
copy, which ``replay_buffer.add`` copies, another greedy-action idiom, helpers at module level).
Both the grader and the public tests must pass them; the one with helpers is also trained, since
the grader's training runs the handout's ``train`` with the submission's functions.
"""

import shutil
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from course import grade

REPO = Path(__file__).resolve().parents[2]

FINAL = """\
            new_goal = episode_experience[-1][3].copy()
            new_reward = env_reward_function(next_state, new_goal)
            replay_buffer.add(
                np.concatenate([state, new_goal]),
                action,
                new_reward,
                np.concatenate([next_state, new_goal]),
            )
"""
FUTURE_DRAW = "future_index = np.random.randint(t, num_steps)"
RANDOM_DRAW = "random_index = np.random.randint(0, num_steps)"
GREEDY = """\
        with torch.no_grad():
            state_and_goal = torch.as_tensor(np.concatenate([state, goal]), device=device)
            action = int(q_net(state_and_goal.unsqueeze(0)).argmax(dim=1).item())
"""
FUTURE_LOOP = """\
            for _ in range(num_relabeled):
                future_index = np.random.randint(t, num_steps)
                new_goal = episode_experience[future_index][3].copy()
                new_reward = env_reward_function(next_state, new_goal)
                replay_buffer.add(
                    np.concatenate([state, new_goal]),
                    action,
                    new_reward,
                    np.concatenate([next_state, new_goal]),
                )
"""
FUTURE_LOOP_REUSING_ARRAYS = """\
            observation = np.concatenate([state, goal])  # made once, its goal overwritten
            next_observation = np.concatenate([next_state, goal])
            for _ in range(num_relabeled):
                future_index = np.random.randint(t, num_steps)
                new_goal = episode_experience[future_index][3]
                observation[len(state):] = new_goal
                next_observation[len(state):] = new_goal
                replay_buffer.add(observation, action, env_reward_function(next_state, new_goal),
                                  next_observation)
"""
HERTYPE = "class HERType(str, enum.Enum):\n"
RELABEL_HELPER = """\
def add_relabeled(replay_buffer, transition, new_goal, env_reward_function):
    \"\"\"Store one relabeled copy of ``transition`` (a helper of the solution).\"\"\"
    state, action, _, next_state, _ = transition
    replay_buffer.add(np.concatenate([state, new_goal]), action,
                      env_reward_function(next_state, new_goal),
                      np.concatenate([next_state, new_goal]))


"""
GREEDY_HELPER = """\
def greedy_action(q_net, state, goal, device):
    \"\"\"The argmax of q_net over concat(state, goal) (a helper of the solution).\"\"\"
    with torch.no_grad():
        x = torch.as_tensor(np.concatenate([state, goal]), device=device)[None]
        return int(q_net(x).argmax(dim=1).item())


def run_episode(
"""

# name -> list of (file, reference text, replacement)
ALTERNATIVES = {
    "stdlib_random": [
        ("trainer.py", FUTURE_DRAW, "future_index = random.randint(t, num_steps - 1)"),
        ("trainer.py", RANDOM_DRAW, "random_index = random.randint(0, num_steps - 1)"),
    ],
    "numpy_generator": [
        ("trainer.py", FUTURE_DRAW,
         "future_index = int(np.random.default_rng().integers(t, num_steps))"),
        ("trainer.py", RANDOM_DRAW,
         "random_index = int(np.random.default_rng().integers(num_steps))"),
    ],
    "indices_drawn_at_once_and_hstack": [
        ("trainer.py", "            for _ in range(num_relabeled):\n                " + FUTURE_DRAW,
         "            for future_index in np.random.randint(t, num_steps, size=num_relabeled):"),
        ("trainer.py", "            for _ in range(num_relabeled):\n                " + RANDOM_DRAW,
         "            for random_index in np.random.choice(num_steps, size=num_relabeled):"),
        ("trainer.py", FINAL,
         "            final_goal = np.array(episode_experience[num_steps - 1][3])\n"
         "            replay_buffer.add(np.hstack((state, final_goal)), action,\n"
         "                              float(env_reward_function(next_state, final_goal)),\n"
         "                              np.hstack((next_state, final_goal)))\n"),
    ],
    "scratch_arrays_reused": [("trainer.py", FUTURE_LOOP, FUTURE_LOOP_REUSING_ARRAYS)],
    "module_level_helpers": [
        ("trainer.py", HERTYPE, RELABEL_HELPER + HERTYPE),
        ("trainer.py", FINAL, "            add_relabeled(replay_buffer, episode_experience[t], "
                              "episode_experience[-1][3], env_reward_function)\n"),
        ("trainer.py", "            for _ in range(num_relabeled):\n                " + RANDOM_DRAW,
         "            for random_index in np.random.randint(0, num_steps, size=num_relabeled):"),
        ("run_episode.py", "def run_episode(\n", GREEDY_HELPER),
        ("run_episode.py", GREEDY, "        action = greedy_action(q_net, state, goal, device)\n"),
    ],
    "greedy_from_numpy_tensor": [
        ("run_episode.py", GREEDY,
         "        x = torch.from_numpy(np.concatenate([state, goal])[None, :]).to(device)\n"
         "        with torch.no_grad():\n"
         "            action = torch.argmax(q_net(x)[0]).item()\n"),
    ],
}


def write_alternative(name, folder):
    sources = {f: (REPO / f).read_text() for f in ("trainer.py", "run_episode.py")}
    for file, old, new in ALTERNATIVES[name]:
        assert sources[file].count(old) == 1, f"{name}: reference text not found exactly once"
        sources[file] = sources[file].replace(old, new)
    folder.mkdir()
    for file, text in sources.items():
        (folder / file).write_text(text)
    return folder


@pytest.fixture(scope="module")
def submissions(tmp_path_factory):
    root = tmp_path_factory.mktemp("alternatives")
    return {name: write_alternative(name, root / name) for name in ALTERNATIVES}


TRAINED = {"module_level_helpers"}  # graded on every test, training included


@pytest.fixture(scope="module")
def graded(submissions):
    relabel_and_episode = ["final.*", "future.*", "random.*", "no_hindsight.*", "run_episode.*"]
    with ThreadPoolExecutor(2) as pool:
        results = pool.map(
            lambda name: grade.grade_submission(
                submissions[name], only=None if name in TRAINED else relabel_and_episode,
                jobs=1),
            submissions)
        return dict(zip(submissions, results, strict=True))


@pytest.mark.parametrize("name", ALTERNATIVES)
def test_correct_alternative_gets_every_point(graded, name):
    result = graded[name]
    lost = {test.name: test.message for test in result.tests if test.score < test.max_score}
    assert not lost, lost
    assert result.tests
    if name in TRAINED:  # graded on every test
        assert result.score == result.max_score == sum(t.max_score for t in result.tests) > 0


@pytest.mark.parametrize("name", ALTERNATIVES)
def test_correct_alternative_passes_the_public_tests(submissions, name, tmp_path):
    workspace = tmp_path / "workspace"
    shutil.copytree(REPO, workspace, ignore=shutil.ignore_patterns(
        ".git", ".venv*", "logs", "dist", "figures", "__pycache__", ".pytest_cache", "course"))
    for file in ("trainer.py", "run_episode.py"):
        shutil.copy(submissions[name] / file, workspace / file)
    result = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
         "tests/test_update_replay_buffer.py", "tests/test_run_episode.py"],
        cwd=workspace, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout[-3000:]
