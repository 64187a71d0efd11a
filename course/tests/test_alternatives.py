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

import numpy as np
import pytest

from course.build.markers import find_regions
from course.grade import grade
from course.grade.graded_tests import build_suite
from course.tests import fills
from course.tests.fills import FINAL, FUTURE, RANDOM, STEP

pytestmark = pytest.mark.slow  # grades submissions end to end

REPO = Path(__file__).resolve().parents[2]


def relabel_loop(draw):
    """A strategy's fill: num_relabeled copies, each goal drawn by the expression ``draw``."""
    return f"""\
for _ in range(num_relabeled):
    index = {draw}
    relabeled_goal = episode_experience[index][3]
    replay_buffer.add(np.concatenate([state, relabeled_goal]), action,
                      env_reward_function(next_state, relabeled_goal),
                      np.concatenate([next_state, relabeled_goal]))
"""


FINAL_HSTACK = """\
final_goal = np.array(episode_experience[num_steps - 1][3])
replay_buffer.add(np.hstack((state, final_goal)), action,
                  float(env_reward_function(next_state, final_goal)),
                  np.hstack((next_state, final_goal)))
"""
FUTURE_DRAWN_AT_ONCE = """\
for future_index in np.random.randint(t, num_steps, size=num_relabeled):
    achieved = episode_experience[future_index][3]
    replay_buffer.add(np.hstack((state, achieved)), action,
                      env_reward_function(next_state, achieved), np.hstack((next_state, achieved)))
"""
RANDOM_DRAWN_AT_ONCE = """\
for random_index in np.random.choice(num_steps, size=num_relabeled):
    achieved = episode_experience[random_index][3]
    replay_buffer.add(np.hstack((state, achieved)), action,
                      env_reward_function(next_state, achieved), np.hstack((next_state, achieved)))
"""
FUTURE_REUSING_ARRAYS = """\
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
RELABEL_HELPER = '''

def add_relabeled(replay_buffer, transition, new_goal, env_reward_function):
    """Store one relabeled copy of ``transition`` (a helper of the solution)."""
    state, action, _, next_state, _ = transition
    replay_buffer.add(np.concatenate([state, new_goal]), action,
                      env_reward_function(next_state, new_goal),
                      np.concatenate([next_state, new_goal]))
'''
GREEDY_HELPER = '''

def greedy_action(q_net, state, goal, device):
    """The argmax of q_net over concat(state, goal) (a helper of the solution)."""
    with torch.no_grad():
        x = torch.as_tensor(np.concatenate([state, goal]), device=device)[None]
        return int(q_net(x).argmax(dim=1).item())
'''


def step(act):
    """run_episode's fill: the action chosen by the lines ``act``, then the rest of the step."""
    return act + """\
next_obs, r, terminated, truncated, info = env.step(action)
next_state = np.asarray(next_obs["observation"], dtype=np.float32)
episode_experience.append((state, action, float(r), next_state, goal))
episodic_return += float(r)
if info["successful_this_state"]:
    succeeded = True
state = next_state
if terminated or truncated:
    break
"""


# name -> (TODO -> the fill of that region, file -> module-level code appended to it)
ALTERNATIVES = {
    "stdlib_random": ({
        FUTURE: relabel_loop("random.randint(t, num_steps - 1)"),
        RANDOM: relabel_loop("random.randint(0, num_steps - 1)"),
    }, {}),
    "numpy_generator": ({
        FUTURE: relabel_loop("int(np.random.default_rng().integers(t, num_steps))"),
        RANDOM: relabel_loop("int(np.random.default_rng().integers(num_steps))"),
    }, {}),
    "indices_drawn_at_once_and_hstack": ({
        FINAL: FINAL_HSTACK, FUTURE: FUTURE_DRAWN_AT_ONCE, RANDOM: RANDOM_DRAWN_AT_ONCE,
    }, {}),
    "scratch_arrays_reused": ({FUTURE: FUTURE_REUSING_ARRAYS}, {}),
    "module_level_helpers": ({
        FINAL: "add_relabeled(replay_buffer, episode_experience[t], episode_experience[-1][3],\n"
               "              env_reward_function)\n",
        RANDOM: "for random_index in np.random.randint(0, num_steps, size=num_relabeled):\n"
                "    add_relabeled(replay_buffer, episode_experience[t],\n"
                "                  episode_experience[random_index][3], env_reward_function)\n",
        STEP: step("action = greedy_action(q_net, state, goal, device)\n"),
    }, {"trainer.py": RELABEL_HELPER, "run_episode.py": GREEDY_HELPER}),
    "greedy_from_numpy_tensor": ({
        STEP: step("x = torch.from_numpy(np.concatenate([state, goal])[None, :]).to(device)\n"
                   "with torch.no_grad():\n"
                   "    action = torch.argmax(q_net(x)[0]).item()\n"),
    }, {}),
}


@pytest.fixture(scope="module")
def submissions(tmp_path_factory):
    root = tmp_path_factory.mktemp("alternatives")
    return {name: fills.write(root / name, fills.submission(region_fills, appended=appended))
            for name, (region_fills, appended) in ALTERNATIVES.items()}


TRAINED = {"module_level_helpers"}  # graded on every test, training included
# The strategy whose region update_replay_buffer runs: an if/elif on her_type picks one region
# (test_update_replay_buffer_runs_only_the_region_of_its_her_type).
HER_TYPE_OF = {FINAL: "final", FUTURE: "future", RANDOM: "random"}


def regions_run(her_type: str) -> set[str]:
    """The TODO regions of the reference's trainer.py whose lines update_replay_buffer runs for
    ``her_type``, on a three-step episode."""
    import trainer

    path = Path(trainer.__file__).resolve()
    regions = find_regions(path.read_text(encoding="utf-8"), "trainer.py")
    ran = set()

    def trace(frame, event, arg):
        if event == "line" and Path(frame.f_code.co_filename).resolve() == path:
            ran.add(frame.f_lineno - 1)  # from 0, as a Region counts
        return trace

    class Buffer:
        def add(self, *transition):
            pass

    states = [np.full(3, i, dtype=np.float32) for i in range(4)]
    episode = [(states[i], i % 2, -1.0, states[i + 1], np.full(3, 9, dtype=np.float32))
               for i in range(3)]
    sys.settrace(trace)
    try:
        trainer.update_replay_buffer(Buffer(), episode, her_type,
                                     lambda achieved, goal: -1.0, num_relabeled=2)
    finally:
        sys.settrace(None)
    return {region.todo for region in regions if any(region.begin < line < region.end
                                                     for line in ran)}


@pytest.mark.parametrize("her_type", ["no_hindsight", "final", "future", "random"])
def test_update_replay_buffer_runs_only_the_region_of_its_her_type(her_type):
    assert regions_run(her_type) == {todo for todo, strategy in HER_TYPE_OF.items()
                                     if strategy == her_type}


def graded_tests_running(todos: set[str]) -> list[str]:
    """The graded tests whose probes run the code of a region in ``todos``: a relabel probe
    calls update_replay_buffer with its her_type, a run_episode probe runs the step. Graded on
    the others, a fill could lose nothing: none of its code would run."""
    her_types = {HER_TYPE_OF[todo] for todo in todos if todo in HER_TYPE_OF}

    def runs_a_region(request):
        if request["kind"] == "relabel":
            return request["args"]["her_type"] in her_types
        return request["kind"] == "run_episode" and STEP in todos

    groups, tests = build_suite()
    running = {group.name for group in groups
               if any(runs_a_region(probe.request()) for probe in group.probes)}
    return [test.name for test in tests if test.group in running]


@pytest.fixture(scope="module")
def graded(submissions):
    def grade_one(name):
        region_fills, _ = ALTERNATIVES[name]
        only = None if name in TRAINED else graded_tests_running(set(region_fills))
        return grade.grade_submission(submissions[name], only=only, jobs=1)

    with ThreadPoolExecutor(2) as pool:
        return dict(zip(submissions, pool.map(grade_one, submissions), strict=True))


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
