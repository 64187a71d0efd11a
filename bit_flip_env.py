"""The bit-flipping environment of the HER paper, as a goal-conditioned gymnasium environment.

The state is a vector of ``num_bits`` bits and so is the goal. Each action flips one bit. The reward
is sparse: 0.0 when the state equals the goal and -1.0 otherwise, so a random policy almost never
sees a reward of 0 once ``num_bits`` is larger than about 10. That is the problem Hindsight
Experience Replay solves.

Observations use the multi-goal form that gymnasium-robotics and most goal-conditioned RL code
expect: a dict with the keys ``observation`` (the bits), ``achieved_goal`` (also the bits: in this
environment the state *is* what has been achieved) and ``desired_goal`` (the goal bits). Every
value is a fresh float32 array of 0.0 and 1.0 of shape ``(num_bits,)``.

    >>> env = BitFlipEnv(num_bits=4)
    >>> observation, info = env.reset(seed=0)
    >>> observation, reward, terminated, truncated, info = env.step(2)   # flip bit 2
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces


class BitFlipEnv(gym.Env):
    """Flip bits until the state equals the goal; an episode lasts at most ``max_steps`` steps."""

    metadata = {"render_modes": []}

    def __init__(self, num_bits: int, max_steps: int | None = None) -> None:
        """Create the environment.

        Args:
            num_bits: length n of the state and goal vectors, an int >= 1.
            max_steps: steps before the episode is truncated; defaults to ``num_bits``, which is
                always enough to reach the goal.
        """
        if not _is_int(num_bits) or num_bits < 1:
            raise ValueError(f"num_bits must be an integer >= 1, got {num_bits!r}")
        if max_steps is None:
            max_steps = num_bits
        if not _is_int(max_steps) or max_steps < 1:
            raise ValueError(f"max_steps must be an integer >= 1, got {max_steps!r}")
        self.num_bits = int(num_bits)
        self.max_steps = int(max_steps)

        bits = spaces.Box(low=0.0, high=1.0, shape=(self.num_bits,), dtype=np.float32)
        self.observation_space = spaces.Dict(
            {"observation": bits, "achieved_goal": bits, "desired_goal": bits}
        )
        self.action_space = spaces.Discrete(self.num_bits)

        self._state: np.ndarray | None = None
        self._goal: np.ndarray | None = None
        self._steps = 0

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, bool]]:
        """Start an episode from a uniformly random state and a different, uniformly random goal.

        Args:
            seed: reseeds the environment's random generator, as in every gymnasium env.
            options: ``{"goal_distance": k}`` draws the goal as the start with exactly ``k``
                bits flipped, ``1 <= k <= num_bits``, chosen uniformly: episodes whose goal is
                exactly ``k`` bits away, to measure how far from its start a trained policy
                reaches its goal. Training never passes it.

        Returns:
            ``(observation, info)``: the observation dict described in the module docstring and
            ``info`` with ``successful_this_state`` and ``is_success``, both False.
        """
        super().reset(seed=seed)
        goal_distance = (options or {}).get("goal_distance")
        if goal_distance is not None and (
            not _is_int(goal_distance) or not 1 <= goal_distance <= self.num_bits
        ):
            raise ValueError(
                f"goal_distance must be an integer in [1, {self.num_bits}], got {goal_distance!r}"
            )
        self._state = self.np_random.integers(0, 2, size=self.num_bits).astype(np.float32)
        if goal_distance is not None:
            self._goal = self._state.copy()
            flipped = self.np_random.choice(self.num_bits, size=int(goal_distance), replace=False)
            self._goal[flipped] = 1.0 - self._goal[flipped]
        else:
            self._goal = self.np_random.integers(0, 2, size=self.num_bits).astype(np.float32)
            # An episode whose start is its goal teaches nothing, so draw the goal again.
            while np.array_equal(self._state, self._goal):
                self._goal = self.np_random.integers(0, 2, size=self.num_bits).astype(np.float32)
        self._steps = 0
        return self._observation(), {"successful_this_state": False, "is_success": False}

    def step(
        self, action: int
    ) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, bool]]:
        """Flip bit ``action``.

        Args:
            action: index of the bit to flip, an int in ``[0, num_bits)``.

        Returns:
            ``(observation, reward, terminated, truncated, info)``: reward is 0.0 if the new state
            equals the goal and -1.0 otherwise; ``terminated`` is True on success; ``truncated`` is
            True when ``max_steps`` steps have been taken without success; ``info`` holds the
            bools ``successful_this_state`` and ``is_success`` (the same value under two names).
        """
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        if not _is_int(action) or not 0 <= action < self.num_bits:
            raise ValueError(
                f"action must be an integer in [0, {self.num_bits}), got {action!r}"
            )
        self._state[int(action)] = 1.0 - self._state[int(action)]
        self._steps += 1

        reward = float(self.compute_reward(self._state, self._goal))
        success = reward == 0.0
        terminated = success
        truncated = not success and self._steps >= self.max_steps
        info = {"successful_this_state": success, "is_success": success}
        return self._observation(), reward, terminated, truncated, info

    def compute_reward(
        self,
        achieved_goal: np.ndarray,
        desired_goal: np.ndarray,
        info: dict[str, Any] | None = None,
    ) -> np.ndarray | float:
        """The reward for reaching ``achieved_goal`` when the goal is ``desired_goal``.

        This is the function HER uses to relabel transitions with a new goal.

        Args:
            achieved_goal: bits reached, shape ``(num_bits,)`` or ``(..., num_bits)``.
            desired_goal: goal bits, the same shape.
            info: unused; accepted for the gymnasium-robotics ``compute_reward`` signature.

        Returns:
            0.0 where all bits match and -1.0 elsewhere: a float for one pair of vectors, a
            float32 array of shape ``(...)`` for a batch.
        """
        achieved_goal = np.asarray(achieved_goal)
        desired_goal = np.asarray(desired_goal)
        if achieved_goal.ndim == 1 and desired_goal.ndim == 1:  # the common case, kept fast
            return 0.0 if np.array_equal(achieved_goal, desired_goal) else -1.0
        matches = np.all(achieved_goal == desired_goal, axis=-1)
        return np.where(matches, 0.0, -1.0).astype(np.float32)

    def _observation(self) -> dict[str, np.ndarray]:
        return {
            "observation": self._state.copy(),
            "achieved_goal": self._state.copy(),
            "desired_goal": self._goal.copy(),
        }


def _is_int(value: Any) -> bool:
    """True for Python and NumPy integers (bools excluded: ``True`` is not a bit index)."""
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


if "BitFlip-v0" not in gym.registry:
    gym.register(id="BitFlip-v0", entry_point="bit_flip_env:BitFlipEnv")
