"""HER relabeling in ``update_replay_buffer``: what a correct solution adds to the replay buffer.

The episodes here are built by hand: state i is a distinct vector, the goal differs from every
state, and the reward function is a distance, so storing the wrong state, goal or reward shows.
The random strategies are checked by what they may and must draw, never by golden values, so any
correct source of randomness (``random``, ``np.random``, a ``Generator``) passes; the global
sources are seeded before each test, so a seeded solution draws the same counts on every run.

``replay_buffer.add`` copies the arrays it is given, so a solution may reuse its arrays between
calls; the recording buffer here copies them too. The one rule about arrays is that
``episode_experience`` is left unchanged (``test_episode_experience_is_left_unchanged``).
"""

import copy
from collections import Counter

import numpy as np
import pytest

from trainer import HERType, seed_everything, update_replay_buffer

student_code = pytest.mark.student_code  # see tests/conftest.py


@pytest.fixture(autouse=True)
def seeded_random_sources():
    """The statistical tests give the same counts on every run: every global random source a
    solution might use (``random``, NumPy, torch) starts from the same seed in each test."""
    seed_everything(0)


def strategy(her_type, *values):
    """A parameter for ``her_type``, marked as student code unless it is no_hindsight."""
    marks = () if HERType(her_type) == HERType.NO_HINDSIGHT else student_code
    return pytest.param(her_type, *values, marks=marks, id=HERType(her_type).value)


# Every strategy; only no_hindsight runs no code of the students.
EVERY_STRATEGY = [strategy(her_type) for her_type in HERType]

STATE_DIM = 3
GOAL = np.array([9.0, -9.0, 9.0], dtype=np.float32)


def make_state(i: int) -> np.ndarray:
    return np.array([i + 0.5, -2.0 * i, 0.25 * i * i], dtype=np.float32)


def make_episode(num_steps: int) -> list:
    """Transitions (s_t, a_t, r_t, s_{t+1}, goal) with s_{t+1} of one the s_t of the next."""
    return [
        (make_state(t), t % 4, -1.0 - t, make_state(t + 1), GOAL.copy())
        for t in range(num_steps)
    ]


def distance_reward(achieved_goal, desired_goal, info=None):
    """A reward that depends on which achieved state it is given, unlike bit flip's 0/-1."""
    return -np.abs(np.asarray(achieved_goal) - np.asarray(desired_goal)).sum(axis=-1)


class RecordingBuffer:
    """Keeps what ``add`` was given, copying the arrays as ``ReplayBuffer.add`` does."""

    def __init__(self):
        self.added = []

    def add(self, observation, action, reward, next_observation):
        self.added.append((np.array(observation), action, reward, np.array(next_observation)))

    def __len__(self):
        return len(self.added)


class Stored:
    """One added transition, split back into its parts and matched to its episode step."""

    def __init__(self, record, episode):
        observation, action, reward, next_observation = record
        observation = np.asarray(observation)
        next_observation = np.asarray(next_observation)
        assert observation.shape == (2 * STATE_DIM,), (
            f"expected an observation concat(state, goal) of shape ({2 * STATE_DIM},), "
            f"got {observation.shape}")
        assert next_observation.shape == (2 * STATE_DIM,)
        self.state, self.goal = observation[:STATE_DIM], observation[STATE_DIM:]
        self.next_state, self.next_goal = next_observation[:STATE_DIM], next_observation[STATE_DIM:]
        self.action = action
        self.reward = float(reward)
        matches = [
            t for t, (state, a, _, next_state, _) in enumerate(episode)
            if np.array_equal(state, self.state) and np.array_equal(next_state, self.next_state)
            and a == action
        ]
        assert len(matches) == 1, (
            "a stored transition must keep the state, action and next_state of one episode step"
        )
        self.t = matches[0]
        assert np.array_equal(self.goal, self.next_goal), (
            "observation and next_observation must carry the same goal"
        )
        self.is_original = np.array_equal(self.goal, GOAL)

    def goal_index(self, episode):
        """Index t' whose next_state is this goal, or None when the goal is no next_state."""
        for t, (_, _, _, next_state, _) in enumerate(episode):
            if np.array_equal(next_state, self.goal):
                return t
        return None


def relabel(episode, her_type, num_relabeled=4):
    # Matched against the episode as it was, so that only the test of that rule fails when
    # update_replay_buffer changes it.
    before = copy.deepcopy(episode)
    buffer = RecordingBuffer()
    update_replay_buffer(buffer, episode, her_type, distance_reward, num_relabeled)
    return buffer, [Stored(record, before) for record in buffer.added]


def relabeled_goal_indices(episode, her_type, repeats, num_relabeled=4):
    """For each step t, how often the goal was the next_state of each t' over many episodes."""
    drawn = {t: Counter() for t in range(len(episode))}
    for _ in range(repeats):
        _, stored = relabel(episode, her_type, num_relabeled)
        for item in stored:
            if not item.is_original:
                drawn[item.t][item.goal_index(episode)] += 1
    return drawn


# --- how many transitions each strategy adds ---------------------------------------------------

@pytest.mark.parametrize(
    ("her_type", "copies_per_step"),
    [strategy("no_hindsight", 1), strategy("final", 2), strategy("future", 1 + 4),
     strategy("random", 1 + 4)],
)
def test_adds_the_right_number_of_transitions(her_type, copies_per_step):
    episode = make_episode(6)
    buffer, _ = relabel(episode, her_type)
    assert len(buffer.added) == copies_per_step * 6


@student_code
@pytest.mark.parametrize("her_type", ["future", "random"])
def test_num_relabeled_sets_the_copies_of_future_and_random(her_type):
    episode = make_episode(5)
    _, stored = relabel(episode, her_type, num_relabeled=7)
    per_step = Counter(item.t for item in stored if not item.is_original)
    assert per_step == {t: 7 for t in range(5)}


@student_code
def test_final_adds_one_copy_whatever_num_relabeled():
    episode = make_episode(5)
    _, stored = relabel(episode, "final", num_relabeled=7)
    per_step = Counter(item.t for item in stored if not item.is_original)
    assert per_step == {t: 1 for t in range(5)}


@pytest.mark.parametrize("her_type", EVERY_STRATEGY)
def test_accepts_the_enum_and_its_string(her_type):
    episode = make_episode(3)
    by_enum, _ = relabel(episode, her_type)
    by_string, _ = relabel(episode, her_type.value)
    assert len(by_enum.added) == len(by_string.added)


# --- the original transitions ------------------------------------------------------------------

@pytest.mark.parametrize("her_type", EVERY_STRATEGY)
def test_every_original_transition_is_stored_once_unchanged(her_type):
    _, stored = relabel(make_episode(6), her_type)
    originals = [item for item in stored if item.is_original]
    assert sorted(item.t for item in originals) == list(range(6))
    for item in originals:
        assert item.reward == pytest.approx(make_episode(6)[item.t][2])


@pytest.mark.parametrize("her_type", EVERY_STRATEGY)
def test_episode_experience_is_left_unchanged(her_type):
    episode = make_episode(6)
    before = copy.deepcopy(episode)
    relabel(episode, her_type)
    rule = "update_replay_buffer changed the episode_experience it was given"
    assert len(episode) == len(before), f"{rule}: {len(before)} transitions became {len(episode)}"
    for t, (after_step, before_step) in enumerate(zip(episode, before, strict=True)):
        assert len(after_step) == len(before_step), f"{rule}: transition {t} was replaced"
        for after_item, before_item in zip(after_step, before_step, strict=True):
            assert np.array_equal(after_item, before_item), f"{rule}: transition {t} changed"


# --- relabeled goals and rewards ----------------------------------------------------------------

@student_code
@pytest.mark.parametrize("her_type", ["final", "future", "random"])
def test_relabeled_reward_is_the_reward_of_next_state_for_the_new_goal(her_type):
    episode = make_episode(6)
    _, stored = relabel(episode, her_type)
    relabeled = [item for item in stored if not item.is_original]
    assert relabeled, f"her_type {her_type!r} stored no relabeled copy"
    for item in relabeled:
        assert item.reward == pytest.approx(distance_reward(item.next_state, item.goal))


@student_code
@pytest.mark.parametrize("her_type", ["final", "future", "random"])
def test_relabeled_goal_is_the_next_state_of_an_episode_step(her_type):
    episode = make_episode(6)
    _, stored = relabel(episode, her_type)
    relabeled = [item for item in stored if not item.is_original]
    assert relabeled, f"her_type {her_type!r} stored no relabeled copy"
    for item in relabeled:
        assert item.goal_index(episode) is not None, (
            "a relabeled goal must be the next_state (achieved state) of a transition"
        )


@student_code
def test_final_goal_is_the_next_state_of_the_last_transition():
    episode = make_episode(6)
    _, stored = relabel(episode, "final")
    relabeled = sorted((item for item in stored if not item.is_original), key=lambda i: i.t)
    final_state = make_state(6)
    for t, item in enumerate(relabeled):
        assert item.t == t
        np.testing.assert_array_equal(item.goal, final_state)
        assert item.reward == pytest.approx(distance_reward(make_state(t + 1), final_state))
    # The last transition reached its own relabeled goal.
    assert relabeled[-1].reward == 0.0


@student_code
def test_future_goals_come_only_from_the_same_or_later_steps():
    episode = make_episode(5)
    drawn = relabeled_goal_indices(episode, "future", repeats=50)
    assert all(drawn[t] for t in range(5)), "every step must get relabeled copies"
    for t, counts in drawn.items():
        assert set(counts) <= set(range(t, 5)), f"step {t} drew goals from steps {sorted(counts)}"


@student_code
def test_future_goals_cover_every_step_from_t_to_the_end_uniformly():
    episode = make_episode(5)
    drawn = relabeled_goal_indices(episode, "future", repeats=300)
    for t, counts in drawn.items():
        allowed = range(t, 5)
        assert set(counts) == set(allowed), f"step {t} drew {sorted(counts)}, not all of t..T-1"
        expected = 300 * 4 / len(allowed)
        for index in allowed:
            assert abs(counts[index] - expected) < 0.25 * expected, (t, dict(counts))


@student_code
def test_future_includes_the_transition_itself():
    episode = make_episode(1)
    _, stored = relabel(episode, "future")
    relabeled = [item for item in stored if not item.is_original]
    assert len(relabeled) == 4
    for item in relabeled:
        np.testing.assert_array_equal(item.goal, make_state(1))
        assert item.reward == 0.0


@student_code
def test_random_goals_cover_the_whole_episode_uniformly():
    episode = make_episode(5)
    drawn = relabeled_goal_indices(episode, "random", repeats=300)
    for t, counts in drawn.items():
        assert set(counts) == set(range(5)), f"step {t} drew {sorted(counts)}, not all of 0..T-1"
        expected = 300 * 4 / 5
        for index in range(5):
            assert abs(counts[index] - expected) < 0.25 * expected, (t, dict(counts))


@student_code
@pytest.mark.parametrize("her_type", ["final", "future", "random"])
def test_episode_of_one_step_relabels_with_its_own_next_state(her_type):
    episode = make_episode(1)
    _, stored = relabel(episode, her_type)
    relabeled = [item for item in stored if not item.is_original]
    assert relabeled, f"her_type {her_type!r} stored no relabeled copy"
    for item in relabeled:
        np.testing.assert_array_equal(item.goal, make_state(1))


@student_code
def test_relabeled_bit_flip_transitions_use_the_env_reward():
    from bit_flip_env import BitFlipEnv

    env = BitFlipEnv(num_bits=4)
    start = np.array([0, 0, 0, 0], dtype=np.float32)
    episode = []
    state = start
    for bit in (0, 1):
        next_state = state.copy()
        next_state[bit] = 1.0
        episode.append((state, bit, -1.0, next_state, np.ones(4, dtype=np.float32)))
        state = next_state
    buffer = RecordingBuffer()
    update_replay_buffer(
        buffer, episode, "final", lambda a, d: env.compute_reward(a, d, None), 4
    )
    relabeled_rewards = sorted(float(r) for o, _, r, _ in buffer.added if o[4:].sum() < 4)
    # Goal (1, 1, 0, 0): step 0 reaches (1, 0, 0, 0), a miss; step 1 reaches it, a hit.
    assert relabeled_rewards == [-1.0, 0.0]
