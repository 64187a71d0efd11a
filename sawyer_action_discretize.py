"""Discrete-action, 2-D view of the Sawyer XY reach environment, for goal-conditioned DQN.

DQN picks one of a finite set of actions, so `SawyerActionDiscretize` replaces the continuous
2-D action of `sawyer_reach_env.SawyerReachXYEnv` by four unit moves of the hand (2 cm each):

    0: -x    1: +x    2: -y    3: +y

It also keeps only the x and y coordinates, so the observation has the same multi-goal form as
the bit-flip environment: a dict of float32 vectors

    observation    hand (x, y)
    achieved_goal  hand (x, y)
    desired_goal   goal (x, y)

Reward (minus the xy distance to the goal, in metres), ``truncated`` after 50 steps, and the
``info`` keys (``hand_distance``, ``is_success``, ``successful_this_state``) come unchanged from
the base environment; ``terminated`` is always False. ``compute_reward`` gives the same reward for
relabeled goals, e.g. ``env.compute_reward(next_state, goal, None)``.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sawyer_reach_env import SawyerReachXYEnv

# Continuous action for each discrete action: a full unit (2 cm) along one axis.
ACTION_DIRECTIONS = np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, -1.0], [0.0, 1.0]], dtype=np.float32)


class SawyerActionDiscretize(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Four discrete moves and xy-only observations on top of `SawyerReachXYEnv`.

    Recording its constructor arguments lets gymnasium rebuild it, so ``env.spec`` and
    ``gymnasium.utils.env_checker.check_env`` work on the wrapped env.

    Args:
        env: a `SawyerReachXYEnv` (possibly already wrapped).

    Attributes:
        max_episode_steps: steps per episode (the base env truncates after this many), 50 by
            default: the episode length main.py trains with (``config.SAWYER_EPISODE_STEPS``).
    """

    def __init__(self, env: gym.Env) -> None:
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.Wrapper.__init__(self, env)
        self.action_space = spaces.Discrete(len(ACTION_DIRECTIONS))
        base_space = env.observation_space
        self.observation_space = spaces.Dict(
            {
                key: _xy_box(base_space[key])
                for key in ("observation", "achieved_goal", "desired_goal")
            }
        )
        self.max_episode_steps = int(env.unwrapped.max_episode_steps)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Reset the base env; returns the xy observation dict and the base env's info."""
        obs, info = self.env.reset(seed=seed, options=options)
        return _xy_obs(obs), info

    def step(
        self, action: int | np.integer
    ) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """Move the hand 2 cm in the direction of ``action`` (0: -x, 1: +x, 2: -y, 3: +y)."""
        index = int(action)
        # int() would silently truncate 1.7 to 1, so compare with the original value too.
        if index != action or not 0 <= index < len(ACTION_DIRECTIONS):
            raise ValueError(f"action must be an integer in 0..3, got {action!r}")
        obs, reward, terminated, truncated, info = self.env.step(ACTION_DIRECTIONS[index].copy())
        return _xy_obs(obs), float(reward), bool(terminated), bool(truncated), info

    def compute_reward(
        self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any = None
    ) -> np.ndarray | float:
        """Minus the xy distance, vectorised: (2,) pairs give a float, (B, 2) give shape (B,).

        Equal to the reward ``step`` returns for the same achieved/desired goals, so it can score
        relabeled goals in hindsight experience replay. ``info`` is ignored and may be None.
        """
        return self.env.unwrapped.compute_reward(achieved_goal, desired_goal, info)


DISCRETE_ENV_ID = "SawyerReachXYDiscrete-v0"


def make_sawyer_reach_discrete(
    render_mode: str | None = None, **kwargs: Any
) -> SawyerActionDiscretize:
    """Build ``SawyerActionDiscretize(SawyerReachXYEnv(render_mode, **kwargs))``, the env that
    ``gym.make("SawyerReachXYDiscrete-v0")`` also gives (with gymnasium's checking wrappers).

    ``kwargs`` go to `SawyerReachXYEnv` (frame_skip, max_episode_steps, width, height, camera).
    """
    return SawyerActionDiscretize(SawyerReachXYEnv(render_mode=render_mode, **kwargs))


# Register once; re-importing the module must not re-register.
if DISCRETE_ENV_ID not in gym.registry:
    gym.register(
        id=DISCRETE_ENV_ID,
        entry_point="sawyer_action_discretize:make_sawyer_reach_discrete",
        max_episode_steps=None,  # the base env truncates itself after max_episode_steps
    )


def _xy_box(box: spaces.Box) -> spaces.Box:
    return spaces.Box(low=box.low[:2], high=box.high[:2], dtype=np.float32)


def _xy_obs(obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    # Fresh float32 copies of the first two coordinates (never views into the base env's arrays).
    return {key: np.array(value[:2], dtype=np.float32) for key, value in obs.items()}
