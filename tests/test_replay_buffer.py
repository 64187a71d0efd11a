"""The replay buffer: FIFO at capacity, dtypes, uniform sampling, copies in and out."""

import numpy as np
import pytest

from replay_buffer import ReplayBuffer


def filled(capacity, count, obs_dim=3, seed=0):
    buffer = ReplayBuffer(capacity, obs_dim, seed=seed)
    for i in range(count):
        buffer.add(np.full(obs_dim, i, np.float32), i % 5, -float(i), np.full(obs_dim, i + 1.0))
    return buffer


def test_len_counts_transitions_up_to_capacity():
    assert len(filled(10, 0)) == 0
    assert len(filled(10, 7)) == 7
    assert len(filled(10, 25)) == 10


def test_overwrites_the_oldest_transitions_when_full():
    buffer = filled(4, 6)
    kept = sorted(buffer.observations[:, 0].tolist())
    assert kept == [2.0, 3.0, 4.0, 5.0]
    batch = buffer.sample(500)
    assert set(batch.observations[:, 0].tolist()) == {2.0, 3.0, 4.0, 5.0}


def test_sample_returns_float32_and_int64_arrays_of_the_batch_shape():
    batch = filled(100, 20, obs_dim=6).sample(32)
    assert batch.observations.shape == (32, 6) and batch.observations.dtype == np.float32
    assert batch.actions.shape == (32,) and batch.actions.dtype == np.int64
    assert batch.rewards.shape == (32,) and batch.rewards.dtype == np.float32
    assert batch.next_observations.shape == (32, 6)
    assert batch.next_observations.dtype == np.float32


def test_sampled_transitions_keep_their_parts_together():
    batch = filled(100, 50).sample(200)
    index = batch.observations[:, 0]
    np.testing.assert_array_equal(batch.actions, index.astype(np.int64) % 5)
    np.testing.assert_array_equal(batch.rewards, -index)
    np.testing.assert_array_equal(batch.next_observations[:, 0], index + 1)


def test_sampling_is_uniform_over_stored_transitions():
    buffer = filled(1000, 10, seed=1)
    counts = np.bincount(buffer.sample(20000).observations[:, 0].astype(int), minlength=10)
    # 2000 expected per transition, standard deviation about 42.
    assert np.all(np.abs(counts - 2000) < 250), counts


def test_fewer_transitions_than_a_batch_still_gives_a_full_batch():
    batch = filled(100, 3).sample(128)
    assert batch.observations.shape == (128, 3)
    assert set(batch.observations[:, 0].tolist()) == {0.0, 1.0, 2.0}


def test_sampling_an_empty_buffer_raises():
    with pytest.raises(ValueError, match="empty"):
        ReplayBuffer(10, 3).sample(1)


def test_same_seed_samples_the_same_batches():
    first = filled(100, 50, seed=7).sample(16).observations
    second = filled(100, 50, seed=7).sample(16).observations
    np.testing.assert_array_equal(first, second)


def test_added_arrays_are_copied_in():
    buffer = ReplayBuffer(10, 2)
    observation = np.array([1.0, 2.0], np.float32)
    next_observation = np.array([3.0, 4.0], np.float32)
    buffer.add(observation, 0, 0.0, next_observation)
    observation[:] = -1.0
    next_observation[:] = -1.0
    batch = buffer.sample(1)
    np.testing.assert_array_equal(batch.observations[0], [1.0, 2.0])
    np.testing.assert_array_equal(batch.next_observations[0], [3.0, 4.0])


def test_sampled_arrays_are_copies_of_the_storage():
    buffer = filled(10, 5)
    batch = buffer.sample(4)
    batch.observations[:] = 99.0
    assert not np.any(buffer.observations == 99.0)


def test_wrong_observation_shape_raises():
    buffer = ReplayBuffer(10, 4)
    with pytest.raises(ValueError, match=r"shape \(4,\)"):
        buffer.add(np.zeros(2, np.float32), 0, 0.0, np.zeros(4, np.float32))
    with pytest.raises(ValueError, match=r"shape \(4,\)"):
        buffer.add(np.zeros(4, np.float32), 0, 0.0, 0.0)


def test_uint8_storage_keeps_bits_exactly_and_samples_float32():
    buffer = ReplayBuffer(10, 4, seed=0, storage_dtype=np.uint8)
    bits = np.array([0.0, 1.0, 1.0, 0.0], np.float32)
    buffer.add(bits, 2, -1.0, 1.0 - bits)
    batch = buffer.sample(3)
    assert buffer.observations.dtype == np.uint8
    assert batch.observations.dtype == np.float32 and batch.next_observations.dtype == np.float32
    np.testing.assert_array_equal(batch.observations, np.tile(bits, (3, 1)))
    np.testing.assert_array_equal(batch.next_observations, np.tile(1.0 - bits, (3, 1)))
