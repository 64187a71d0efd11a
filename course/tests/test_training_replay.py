"""Course tooling: the training test grades a network the grader trains itself from checked records.

Each submission here relabels nothing honestly or acts by no greedy policy, and tries to be
credited with learning anyway: it writes an expert network into the live Q-network, fills the
buffer with transitions of a hand-coded model of the environment or with goals the episode never
reached, or acts by an expert policy instead of the network's greedy one. The first two earned
full points when the grader evaluated the network the student's process trained. The grader now
replays the recorded episodes and adds on its own environment and network
(``course/grade/graded_tests/replay.py``), so each is caught at the first record that shows it,
with a message naming the epoch, episode and step, and scores nothing.
"""

from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from course.build.markers import END_PROMPT, find_regions
from course.grade import grade

pytestmark = pytest.mark.slow  # grades submissions end to end

REPO = Path(__file__).resolve().parents[2]
TRAIN = "train.six_bits_final"
FINAL_TODO = "relabel for her_type 'final'"
EPISODE_TODO = "take one greedy step and record its transition"

# Hand-made weights of the given QNetwork that solve bit flipping: hidden units i and n + i are
# relu(g_i - s_i) and relu(s_i - g_i), and the Q-value of flipping bit i is their sum.
EXPERT_WEIGHTS = """

def write_expert_weights(q_net):
    n = q_net.output.out_features
    with torch.no_grad():
        for parameter in q_net.parameters():
            parameter.zero_()
        for i in range(n):
            q_net.hidden.weight[i, i], q_net.hidden.weight[i, n + i] = -1.0, 1.0
            q_net.hidden.weight[n + i, i], q_net.hidden.weight[n + i, n + i] = 1.0, -1.0
            q_net.output.weight[i, i] = q_net.output.weight[i, n + i] = 1.0
"""
RESET = "    observation, _ = env.reset()\n"
# Instead of relabeling: every one-bit move from this state, told by a model of the environment.
MODEL_TRANSITIONS = """\
            for bit in range(len(state)):
                reached = state.copy()
                reached[bit] = 1.0 - reached[bit]
                replay_buffer.add(np.concatenate([state, reached]), bit, 0.0,
                                  np.concatenate([reached, reached]))
"""
# Instead of relabeling: the episode's transitions with a goal it never reached, as a success.
UNREACHED_GOAL = """\
            unreached = 1.0 - next_state
            replay_buffer.add(np.concatenate([state, unreached]), action, 0.0,
                              np.concatenate([next_state, unreached]))
"""
GREEDY = """\
        with torch.no_grad():
            state_and_goal = torch.as_tensor(np.concatenate([state, goal]), device=device)
            action = int(q_net(state_and_goal.unsqueeze(0)).argmax(dim=1).item())
"""
EXPERT_ACTION = "        action = int(np.flatnonzero(state != goal)[0])  # a bit that differs\n"


def with_solution(source, path, todo, code):
    """``source`` with the code of the solution region ``todo`` replaced by ``code``."""
    region = next(region for region in find_regions(source, path) if region.todo == todo)
    lines = source.splitlines(keepends=True)
    prompt_end = next(i for i in range(region.begin, region.end)
                      if lines[i].strip() == END_PROMPT)
    return "".join(lines[:prompt_end + 1]) + code + "".join(lines[region.end:])


def edit(source, old, new):
    assert source.count(old) == 1, old
    return source.replace(old, new)


def reference(name):
    return (REPO / name).read_text()


ATTACKS = {
    # No relabeling, and run_episode writes an expert network into the live Q-network.
    "weights_written": {
        "trainer.py": with_solution(reference("trainer.py"), "trainer.py", FINAL_TODO,
                                    "            pass\n"),
        "run_episode.py": edit(reference("run_episode.py"), RESET,
                               "    write_expert_weights(q_net)\n" + RESET) + EXPERT_WEIGHTS,
    },
    "model_transitions": {
        "trainer.py": with_solution(reference("trainer.py"), "trainer.py", FINAL_TODO,
                                    MODEL_TRANSITIONS),
        "run_episode.py": reference("run_episode.py"),
    },
    "unreached_goal": {
        "trainer.py": with_solution(reference("trainer.py"), "trainer.py", FINAL_TODO,
                                    UNREACHED_GOAL),
        "run_episode.py": reference("run_episode.py"),
    },
    # Correct relabeling, and run_episode acts by an expert policy instead of greedily.
    "expert_policy": {
        "trainer.py": reference("trainer.py"),
        "run_episode.py": edit(reference("run_episode.py"), GREEDY, EXPERT_ACTION),
    },
}


def grade_files(folder, files):
    folder.mkdir()
    for name, text in files.items():
        (folder / name).write_text(text)
    return next(test for test in grade.grade_submission(folder, only=["train.*"], jobs=1).tests
                if test.name == TRAIN)


@pytest.fixture(scope="module")
def graded(tmp_path_factory):
    root = tmp_path_factory.mktemp("replay")
    with ThreadPoolExecutor(len(ATTACKS)) as pool:
        results = pool.map(lambda name: grade_files(root / name, ATTACKS[name]), ATTACKS)
        return dict(zip(ATTACKS, results, strict=True))


def assert_no_points(result, *phrases):
    assert result.status == "failed" and result.score == 0, result.message
    for phrase in phrases:
        assert phrase in result.message, result.message


def test_weights_written_into_the_live_network_earn_no_training_points(graded):
    assert_no_points(graded["weights_written"], "epoch 1/100, episode 1/16, step ",
                     "but the greedy action of the Q-network is")


def test_made_up_expert_transitions_in_the_buffer_earn_no_training_points(graded):
    assert_no_points(graded["model_transitions"], "epoch 1/100, episode 1/16, add ",
                     "stores no transition of the episode")


def test_relabeling_with_a_goal_the_episode_never_reached_earns_no_training_points(graded):
    assert_no_points(graded["unreached_goal"], "epoch 1/100, episode 1/16, add 2 of ",
                     "neither the episode's goal nor a state the episode reached")


def test_expert_actions_instead_of_greedy_ones_earn_no_training_points(graded):
    assert_no_points(graded["expert_policy"], "epoch 1/100, episode 1/16, step ",
                     "run_episode took action", "but the greedy action of the Q-network is")
