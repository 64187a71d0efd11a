"""How fast the discrete Sawyer env steps with random actions, at two frame skips.

    python -m research.sawyer_speed

``research/benchmark.py`` reports the same rate beside its Sawyer training runs.
"""

from __future__ import annotations

import time
from typing import Any

from sawyer_action_discretize import make_sawyer_reach_discrete
from sawyer_reach_env import DEFAULT_FRAME_SKIP


def measure_steps_per_second(num_steps: int = 5000, seed: int = 0, **env_kwargs: Any) -> float:
    """Time the discrete env with random actions, resetting whenever an episode ends.

    Args:
        num_steps: env steps to time (resets are timed too but not counted as steps).
        seed: seeds the env and its action space.
        env_kwargs: passed to `make_sawyer_reach_discrete`, e.g. ``frame_skip=50``.

    Returns:
        Env steps per second of wall-clock time.
    """
    env = make_sawyer_reach_discrete(**env_kwargs)
    env.action_space.seed(seed)
    actions = [env.action_space.sample() for _ in range(num_steps)]
    start = time.perf_counter()
    env.reset(seed=seed)
    for action in actions:
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    elapsed = time.perf_counter() - start
    env.close()
    return num_steps / elapsed


if __name__ == "__main__":
    for frame_skip in (DEFAULT_FRAME_SKIP, 50):
        rate = measure_steps_per_second(frame_skip=frame_skip)
        print(f"frame_skip={frame_skip}: {rate:,.0f} env steps/s")
