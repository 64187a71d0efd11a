"""The bit-flipping environment: the multi-goal API the trainer and the grader rely on."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from bit_flip_env import BitFlipEnv


def test_observation_is_a_multi_goal_dict_of_float32_bits():
    env = BitFlipEnv(num_bits=7)
    observation, info = env.reset(seed=0)
    assert set(observation) == {"observation", "achieved_goal", "desired_goal"}
    for value in observation.values():
        assert value.dtype == np.float32
        assert value.shape == (7,)
        assert set(np.unique(value)) <= {0.0, 1.0}
    np.testing.assert_array_equal(observation["observation"], observation["achieved_goal"])
    assert info == {"successful_this_state": False, "is_success": False}


def test_reset_never_starts_at_the_goal():
    env = BitFlipEnv(num_bits=1)
    for seed in range(50):
        observation, _ = env.reset(seed=seed)
        assert not np.array_equal(observation["observation"], observation["desired_goal"])


def test_reset_draws_start_and_goal_uniformly():
    env = BitFlipEnv(num_bits=3)
    env.reset(seed=0)
    starts, goals = [], []
    for _ in range(4000):
        observation, _ = env.reset()
        starts.append(observation["observation"] @ [4, 2, 1])
        goals.append(observation["desired_goal"] @ [4, 2, 1])
    # Every one of the 8 states is drawn about 1/8 of the time (500 each, std about 21).
    for draws in (starts, goals):
        counts = np.bincount(np.array(draws, dtype=int), minlength=8)
        assert np.all(np.abs(counts - 500) < 120), counts


def test_goal_distance_option_flips_exactly_that_many_bits():
    env = BitFlipEnv(num_bits=10)
    env.reset(seed=0)
    for distance in (1, 4, 10):
        observation, _ = env.reset(options={"goal_distance": distance})
        differing = observation["observation"] != observation["desired_goal"]
        assert differing.sum() == distance


def test_goal_distance_option_chooses_the_flipped_bits_uniformly():
    env = BitFlipEnv(num_bits=4)
    env.reset(seed=0)
    counts = np.zeros(4)
    for _ in range(2000):
        observation, _ = env.reset(options={"goal_distance": 1})
        counts += observation["observation"] != observation["desired_goal"]
    # Each bit is the flipped one about 1/4 of the time (500 each, std about 19).
    assert np.all(np.abs(counts - 500) < 100), counts


def test_empty_options_draw_the_same_episodes_as_no_options():
    plain, with_empty_options = BitFlipEnv(num_bits=6), BitFlipEnv(num_bits=6)
    for seed in range(20):
        a, _ = plain.reset(seed=seed)
        b, _ = with_empty_options.reset(seed=seed, options={})
        for key in a:
            np.testing.assert_array_equal(a[key], b[key])


@pytest.mark.parametrize("distance", [0, 11, 2.0, "3", True])
def test_invalid_goal_distance_raises_value_error_naming_the_range(distance):
    env = BitFlipEnv(num_bits=10)
    with pytest.raises(ValueError, match=r"goal_distance.*\[1, 10\]"):
        env.reset(seed=0, options={"goal_distance": distance})


def test_step_flips_exactly_the_chosen_bit():
    env = BitFlipEnv(num_bits=5)
    observation, _ = env.reset(seed=1)
    before = observation["observation"]
    after, *_ = env.step(3)
    expected = before.copy()
    expected[3] = 1.0 - expected[3]
    np.testing.assert_array_equal(after["observation"], expected)
    np.testing.assert_array_equal(after["achieved_goal"], expected)
    np.testing.assert_array_equal(after["desired_goal"], observation["desired_goal"])


def _solve(env, observation):
    """Flip each wrong bit once, returning every step's result."""
    wrong = np.flatnonzero(observation["observation"] != observation["desired_goal"])
    return [env.step(int(bit)) for bit in wrong]


def test_reward_is_minus_one_until_the_goal_then_zero_and_terminated():
    env = BitFlipEnv(num_bits=6)
    observation, _ = env.reset(seed=3)
    results = _solve(env, observation)
    for _, reward, terminated, truncated, info in results[:-1]:
        assert reward == -1.0 and type(reward) is float
        assert not terminated and not truncated
        assert info == {"successful_this_state": False, "is_success": False}
    _, reward, terminated, truncated, info = results[-1]
    assert reward == 0.0 and type(reward) is float
    assert terminated and not truncated
    assert info == {"successful_this_state": True, "is_success": True}
    assert all(type(value) is bool for value in info.values())


def test_episode_is_truncated_after_max_steps():
    env = BitFlipEnv(num_bits=4)
    observation, _ = env.reset(seed=0)
    already_right = np.flatnonzero(observation["observation"] == observation["desired_goal"])
    assert already_right.size > 0, "the test needs a seed whose start has a bit already right"
    # Flipping a bit that is already right, back and forth, never reaches the goal.
    flags = [env.step(int(already_right[0]))[2:4] for _ in range(4)]
    assert [truncated for _, truncated in flags] == [False, False, False, True]
    assert not any(terminated for terminated, _ in flags)


def test_max_steps_defaults_to_num_bits_and_can_be_set():
    assert BitFlipEnv(num_bits=9).max_steps == 9
    assert BitFlipEnv(num_bits=9, max_steps=20).max_steps == 20


def test_same_seed_gives_the_same_episodes():
    def episode_starts(seed):
        env = BitFlipEnv(num_bits=10)
        first, _ = env.reset(seed=seed)
        second, _ = env.reset()
        return np.concatenate([first["observation"], first["desired_goal"],
                               second["observation"], second["desired_goal"]])

    np.testing.assert_array_equal(episode_starts(5), episode_starts(5))
    assert not np.array_equal(episode_starts(5), episode_starts(6))


def test_returned_arrays_are_copies_of_the_internal_state():
    env = BitFlipEnv(num_bits=4)
    observation, _ = env.reset(seed=0)
    kept = {key: value.copy() for key, value in observation.items()}
    observation["observation"][:] = 7.0
    observation["desired_goal"][:] = 7.0
    next_observation, *_ = env.step(0)
    assert not np.shares_memory(next_observation["observation"], next_observation["achieved_goal"])
    assert np.all(next_observation["observation"] != 7.0)
    np.testing.assert_array_equal(next_observation["desired_goal"], kept["desired_goal"])


@pytest.mark.parametrize("action", [-1, 4, 2.0, "1", None, True])
def test_invalid_action_raises_value_error_naming_the_range(action):
    env = BitFlipEnv(num_bits=4)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"\[0, 4\)"):
        env.step(action)


def test_numpy_integer_actions_are_accepted():
    env = BitFlipEnv(num_bits=4)
    env.reset(seed=0)
    env.step(np.int64(2))


@pytest.mark.parametrize("num_bits", [0, -3, 2.5, "6"])
def test_invalid_num_bits_raises_value_error(num_bits):
    with pytest.raises(ValueError, match="num_bits"):
        BitFlipEnv(num_bits=num_bits)


def test_compute_reward_is_vectorised_and_equals_the_step_reward():
    env = BitFlipEnv(num_bits=5)
    observation, _ = env.reset(seed=2)
    achieved, rewards = [], []
    for action in [0, 1, 2, 3, 4, 0, 1]:
        observation, reward, terminated, truncated, _ = env.step(action)
        achieved.append(observation["achieved_goal"])
        rewards.append(reward)
        if terminated or truncated:
            break
    goals = np.tile(observation["desired_goal"], (len(achieved), 1))
    batch = env.compute_reward(np.stack(achieved), goals, None)
    assert batch.shape == (len(achieved),)
    np.testing.assert_array_equal(batch, rewards)
    single = env.compute_reward(achieved[-1], observation["desired_goal"], None)
    assert single == rewards[-1] and isinstance(single, float)


def test_compute_reward_handles_extra_batch_dimensions():
    env = BitFlipEnv(num_bits=3)
    achieved = np.zeros((2, 4, 3), dtype=np.float32)
    desired = np.zeros((2, 4, 3), dtype=np.float32)
    desired[1, 2, 0] = 1.0
    expected = np.zeros((2, 4), dtype=np.float32)
    expected[1, 2] = -1.0
    np.testing.assert_array_equal(env.compute_reward(achieved, desired, {}), expected)


def test_passes_gymnasium_env_checker():
    check_env(BitFlipEnv(num_bits=8), skip_render_check=True)


def test_registered_with_gymnasium():
    env = gym.make("BitFlip-v0", num_bits=15)
    observation, _ = env.reset(seed=0)
    assert observation["observation"].shape == (15,)
    assert env.unwrapped.max_steps == 15
