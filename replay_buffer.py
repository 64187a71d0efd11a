"""A fixed-capacity replay buffer of transitions, stored in preallocated NumPy arrays.

When the buffer is full, each new transition overwrites the oldest one (first in, first out).
Adding and sampling cost the same however full the buffer is. The arrays are allocated with
``np.zeros``, whose pages the operating system only backs with memory once they are written, so
memory use grows with the number of transitions stored, not with ``capacity``. Observations
made of 0s and 1s (bit vectors) can be stored as ``np.uint8``: exact, and a quarter of the memory
of float32.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import numpy.typing


class Batch(NamedTuple):
    """A minibatch of B transitions."""

    observations: np.ndarray  # (B, obs_dim) float32
    actions: np.ndarray  # (B,) int64
    rewards: np.ndarray  # (B,) float32
    next_observations: np.ndarray  # (B, obs_dim) float32


class ReplayBuffer:
    """Stores ``(observation, action, reward, next_observation)`` transitions.

    For goal-conditioned RL an observation is ``concat(state, goal)``, so one stored transition
    already knows which goal it was trying to reach.
    """

    def __init__(
        self,
        capacity: int,
        obs_dim: int,
        seed: int | None = None,
        storage_dtype: np.typing.DTypeLike = np.float32,
    ) -> None:
        """Create an empty buffer.

        Args:
            capacity: the most transitions kept; older ones are overwritten first.
            obs_dim: length of one (goal-conditioned) observation vector.
            seed: seed of the generator that ``sample`` draws indices from.
            storage_dtype: dtype the observations are kept in; ``sample`` always returns
                float32. Use ``np.uint8`` only for observations of whole numbers in [0, 255].
        """
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}")
        self.capacity = capacity
        self.obs_dim = obs_dim
        self.observations = np.zeros((capacity, obs_dim), dtype=storage_dtype)
        self.actions = np.zeros(capacity, dtype=np.int64)
        self.rewards = np.zeros(capacity, dtype=np.float32)
        self.next_observations = np.zeros((capacity, obs_dim), dtype=storage_dtype)
        self.next_index = 0  # where the next transition is written
        self.size = 0
        self.rng = np.random.default_rng(seed)

    def __len__(self) -> int:
        return self.size

    def add(
        self,
        observation: np.ndarray,
        action: int,
        reward: float,
        next_observation: np.ndarray,
    ) -> None:
        """Store one transition; the arrays are copied, so the caller may reuse them.

        Args:
            observation: ``concat(state, goal)``, shape ``(obs_dim,)``.
            action: the discrete action taken, an int.
            reward: the reward received, a float.
            next_observation: ``concat(next_state, goal)``, shape ``(obs_dim,)``.
        """
        for name, value in (("observation", observation), ("next_observation", next_observation)):
            if np.shape(value) != (self.obs_dim,):
                raise ValueError(
                    f"{name} must have shape ({self.obs_dim},), got {np.shape(value)}"
                )
        i = self.next_index
        self.observations[i] = observation
        self.actions[i] = action
        self.rewards[i] = reward
        self.next_observations[i] = next_observation
        self.next_index = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, batch_size: int) -> Batch:
        """Draw ``batch_size`` transitions uniformly at random, with replacement.

        Because indices are drawn with replacement, a buffer holding fewer than ``batch_size``
        transitions still returns a full batch (with repeats). Sampling an empty buffer raises
        ``ValueError``. The returned arrays are copies.
        """
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        indices = self.rng.integers(0, self.size, size=batch_size)
        return Batch(
            self.observations[indices].astype(np.float32, copy=False),
            self.actions[indices],
            self.rewards[indices],
            self.next_observations[indices].astype(np.float32, copy=False),
        )
