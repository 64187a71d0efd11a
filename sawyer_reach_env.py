"""Sawyer XY reach: a goal-conditioned MuJoCo environment for the HER assignment.

A simulated 7-joint Sawyer-like arm stands beside a table. Its hand (gripper pointing down) moves
in a horizontal plane 5.5 cm above the table; every episode draws a goal position in that plane
and the task is to bring the hand to it.

How the arm is moved
    The hand is welded to an invisible *mocap* body: a body whose position we set directly. Each
    `step` moves the mocap target by ``0.02 * clip(action, -1, 1)`` metres in x and y, keeps it
    inside the hand box ``x in [-0.2, 0.2]``, ``y in [0.55, 0.75]`` (z fixed at 0.055), and then
    runs a number of physics substeps while the weld pulls the arm after the target. The arm's
    joints are therefore never commanded directly; the physics works out the joint motion.

Spaces
    action       ``Box(-1, 1, (2,), float32)``: desired hand move in x and y, in units of 2 cm.
    observation  ``Dict`` of float32 arrays of shape (3,):
                 ``observation``   hand position (x, y, z) in metres,
                 ``achieved_goal`` hand position again (the goal-space view of the state),
                 ``desired_goal``  goal position (x, y, 0.055).

Reward and success
    ``reward = -|hand_xy - goal_xy|`` (dense, in metres, a Python float). A state counts as
    successful when that distance is below 3 cm. The environment never terminates an episode; it
    reports ``truncated=True`` after ``max_episode_steps`` steps (50 by default).

``compute_reward(achieved_goal, desired_goal, info)`` is the same reward as a vectorised function,
which is what Hindsight Experience Replay needs to score relabeled goals.

For the assignment, ``sawyer_action_discretize.SawyerActionDiscretize`` wraps this env with four
discrete actions and 2-D observations.
"""

from __future__ import annotations

import os
import pathlib
import sys
from typing import Any, ClassVar

# MuJoCo picks its OpenGL backend when it is imported. EGL renders headless (no display needed)
# on Linux, including on a plain CPU through Mesa. Other platforms keep MuJoCo's own default,
# because "egl" is not a valid choice there.
if sys.platform.startswith("linux"):
    os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

MODEL_PATH = pathlib.Path(__file__).resolve().parent / "assets" / "sawyer_xy_reach.xml"

ENV_ID = "SawyerReachXY-v0"

# The box the hand (and goals) live in, in metres. z is the same at both ends: the task is planar.
HAND_LOW = np.array([-0.2, 0.55, 0.055])
HAND_HIGH = np.array([0.2, 0.75, 0.055])
# One unit of action moves the mocap target this far (metres).
ACTION_SCALE = 0.02
# A state is successful when the hand is closer than this to the goal in the xy plane (metres).
SUCCESS_DISTANCE = 0.03
# Physics substeps per env step (2 ms each). 25 substeps with the model's 10 ms weld time constant
# track a 2 cm move as closely as the original 50 substeps with a 20 ms time constant did (both end
# within 1 mm of the target), at half the cost. Pass frame_skip=50 for the original setting.
DEFAULT_FRAME_SKIP = 25
# Slack around the hand box in the observation bounds: the hand trails the mocap target by about
# a millimetre, and the bounds must hold even if a student changes the physics settings.
_OBS_MARGIN = 0.05


class SawyerReachXYEnv(gym.Env[dict[str, np.ndarray], np.ndarray]):
    """Goal-conditioned reaching with a mocap-driven Sawyer-like arm (see the module docstring).

    Args:
        render_mode: ``None`` or ``"rgb_array"`` (``render()`` then returns an HxWx3 uint8 image).
        frame_skip: physics substeps of 2 ms per env step, >= 1.
        max_episode_steps: steps after which ``truncated`` becomes True, >= 1.
        width: rendered image width in pixels (at most 1024, the model's offscreen buffer).
        height: rendered image height in pixels (at most 1024).
        camera: camera to render from, ``"perspective"`` or ``"top"``.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(
        self,
        render_mode: str | None = None,
        frame_skip: int = DEFAULT_FRAME_SKIP,
        max_episode_steps: int = 50,
        width: int = 480,
        height: int = 480,
        camera: str = "perspective",
    ) -> None:
        super().__init__()
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be None or one of {self.metadata['render_modes']}, "
                f"got {render_mode!r}"
            )
        if int(frame_skip) != frame_skip or frame_skip < 1:
            raise ValueError(f"frame_skip must be a positive integer, got {frame_skip!r}")
        if int(max_episode_steps) != max_episode_steps or max_episode_steps < 1:
            raise ValueError(
                f"max_episode_steps must be a positive integer, got {max_episode_steps!r}"
            )
        self.render_mode = render_mode
        self.frame_skip = int(frame_skip)
        self.max_episode_steps = int(max_episode_steps)
        self.width = int(width)
        self.height = int(height)

        self.model = mujoco.MjModel.from_xml_path(str(MODEL_PATH))
        self.data = mujoco.MjData(self.model)
        self._hand_id = self.model.body("hand").id
        self._home_key = self.model.key("home").id
        self._goal_site_ids = [self.model.site("goal").id, self.model.site("goal_ball").id]
        # Fail here rather than at the first render(): images cannot exceed the offscreen buffer.
        max_width, max_height = self.model.vis.global_.offwidth, self.model.vis.global_.offheight
        if not (1 <= self.width <= max_width and 1 <= self.height <= max_height):
            raise ValueError(
                f"width and height must be in 1..{max_width} and 1..{max_height}, "
                f"got {self.width}x{self.height}"
            )
        try:
            self._camera_id = self.model.camera(camera).id
        except KeyError:
            raise ValueError(f"unknown camera {camera!r}; use 'perspective' or 'top'") from None
        self.camera = camera
        # Each env step is frame_skip substeps; a video at render_fps plays in real time.
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.dt)}

        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        hand_space = spaces.Box(
            low=(HAND_LOW - _OBS_MARGIN).astype(np.float32),
            high=(HAND_HIGH + _OBS_MARGIN).astype(np.float32),
            dtype=np.float32,
        )
        self.observation_space = spaces.Dict(
            {
                "observation": hand_space,
                "achieved_goal": hand_space,
                # Goals fill the hand box exactly in xy; z is always 0.055 but gets the same slack
                # as the hand (a Box whose low equals its high makes the env checker warn).
                "desired_goal": spaces.Box(
                    low=np.array([*HAND_LOW[:2], HAND_LOW[2] - _OBS_MARGIN], dtype=np.float32),
                    high=np.array([*HAND_HIGH[:2], HAND_HIGH[2] + _OBS_MARGIN], dtype=np.float32),
                    dtype=np.float32,
                ),
            }
        )

        self._goal = np.array([0.0, 0.65, HAND_LOW[2]])
        self._elapsed_steps: int | None = None  # None until the first reset()
        self._renderer: Any = None  # mujoco.Renderer, created on the first render()

    @property
    def dt(self) -> float:
        """Simulated seconds per env step."""
        return float(self.model.opt.timestep) * self.frame_skip

    @property
    def goal(self) -> np.ndarray:
        """Copy of the current goal position (x, y, z)."""
        return self._goal.copy()

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Put the arm in its fixed home pose and draw a new goal.

        Args:
            seed: seeds ``self.np_random``; the same seed gives the same goals and trajectory.
            options: optional ``{"goal": (x, y)}`` to set the goal instead of drawing it; it must
                lie inside the hand box.

        Returns:
            ``(observation, info)`` as described in the module docstring.
        """
        super().reset(seed=seed)
        mujoco.mj_resetDataKeyframe(self.model, self.data, self._home_key)
        mujoco.mj_forward(self.model, self.data)
        # Start the mocap target exactly at the hand, so the weld starts with no pull.
        self.data.mocap_pos[0] = self.data.xpos[self._hand_id]
        self.data.mocap_quat[0] = self.data.xquat[self._hand_id]

        if options is not None and options.get("goal") is not None:
            goal_xy = np.asarray(options["goal"], dtype=np.float64).reshape(-1)[:2]
            if (
                goal_xy.shape != (2,)
                or np.any(goal_xy < HAND_LOW[:2] - 1e-9)
                or np.any(goal_xy > HAND_HIGH[:2] + 1e-9)
            ):
                raise ValueError(
                    f"options['goal'] must be an (x, y) inside the hand box, got "
                    f"{options['goal']!r}"
                )
        else:
            goal_xy = self.np_random.uniform(HAND_LOW[:2], HAND_HIGH[:2])
        self._goal = np.array([goal_xy[0], goal_xy[1], HAND_LOW[2]])
        # Move the visual markers (sites have no mass and never collide) to the new goal.
        for site_id in self._goal_site_ids:
            self.model.site_pos[site_id, :2] = goal_xy
        mujoco.mj_kinematics(self.model, self.data)

        self._elapsed_steps = 0
        obs = self._get_obs()
        _, info = self._reward_and_info(obs)
        return obs, info

    def step(
        self, action: np.ndarray
    ) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """Move the mocap target by ``0.02 * clip(action, -1, 1)`` m in x, y and simulate.

        Returns:
            ``(observation, reward, terminated, truncated, info)``; ``terminated`` is always
            False, ``truncated`` is True from step ``max_episode_steps`` on. ``info`` holds
            ``hand_distance`` (float), ``is_success`` and ``successful_this_state`` (bool).
        """
        if self._elapsed_steps is None:
            raise RuntimeError("call reset() before step()")
        delta = np.asarray(action, dtype=np.float64)
        if delta.shape != (2,) or not np.all(np.isfinite(delta)):
            raise ValueError(f"action must be 2 finite numbers, got {action!r}")
        delta = np.clip(delta, -1.0, 1.0) * ACTION_SCALE

        target = self.data.mocap_pos[0].copy()
        target[:2] = np.clip(target[:2] + delta, HAND_LOW[:2], HAND_HIGH[:2])
        target[2] = HAND_LOW[2]
        self.data.mocap_pos[0] = target
        mujoco.mj_step(self.model, self.data, nstep=self.frame_skip)
        # mj_step leaves body positions from before its last integration; refresh them so the
        # observation matches the current joint angles.
        mujoco.mj_kinematics(self.model, self.data)

        self._elapsed_steps += 1
        obs = self._get_obs()
        reward, info = self._reward_and_info(obs)
        truncated = self._elapsed_steps >= self.max_episode_steps
        return obs, reward, False, truncated, info

    def compute_reward(
        self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any = None
    ) -> np.ndarray | float:
        """Minus the xy distance between achieved and desired goals, vectorised.

        Args:
            achieved_goal: array of shape (..., k) with k >= 2; only x and y (the first two
                components) are used, so hand xyz and hand xy both work.
            desired_goal: array broadcastable to ``achieved_goal``'s shape.
            info: ignored (kept for the standard goal-env signature); may be None.

        Returns:
            float64 array of the leading shape, e.g. (B, k) -> (B,); a Python float for a single
            pair. ``step`` computes its reward with this function, so the values are identical.
        """
        achieved = np.asarray(achieved_goal, dtype=np.float64)
        desired = np.asarray(desired_goal, dtype=np.float64)
        if achieved.shape[-1] < 2 or desired.shape[-1] < 2:
            raise ValueError("goals need at least x and y in their last axis")
        dx = achieved[..., 0] - desired[..., 0]
        dy = achieved[..., 1] - desired[..., 1]
        # Written out rather than np.linalg.norm so one pair and a batch give bit-identical values.
        reward = -np.sqrt(dx * dx + dy * dy)
        if reward.ndim == 0:
            return float(reward)
        return reward

    def render(self) -> np.ndarray | None:
        """Return an (height, width, 3) uint8 image in ``rgb_array`` mode (None otherwise)."""
        if self.render_mode is None:
            gym.logger.warn(
                "render() called without a render_mode; create the env with "
                "render_mode='rgb_array' to get images."
            )
            return None
        if self._renderer is None:
            # Created lazily: training without rendering never needs an OpenGL context.
            self._renderer = mujoco.Renderer(self.model, height=self.height, width=self.width)
        self._renderer.update_scene(self.data, camera=self._camera_id)
        return self._renderer.render()

    def close(self) -> None:
        """Free the renderer's OpenGL resources (the env can still render again afterwards)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        super().close()

    def _get_obs(self) -> dict[str, np.ndarray]:
        # astype makes new arrays, so callers never hold views into MuJoCo's live buffers.
        hand = self.data.xpos[self._hand_id]
        return {
            "observation": hand.astype(np.float32),
            "achieved_goal": hand.astype(np.float32),
            "desired_goal": self._goal.astype(np.float32),
        }

    def _reward_and_info(self, obs: dict[str, np.ndarray]) -> tuple[float, dict[str, Any]]:
        # Scored on the float32 observation, so compute_reward(obs...) reproduces it exactly.
        reward = float(self.compute_reward(obs["achieved_goal"], obs["desired_goal"], None))
        distance = -reward
        success = bool(distance < SUCCESS_DISTANCE)
        info = {
            "hand_distance": distance,
            "is_success": success,
            "successful_this_state": success,
        }
        return reward, info


# Register once; re-importing the module (or importing it under pytest) must not re-register.
if ENV_ID not in gym.registry:
    gym.register(
        id=ENV_ID,
        entry_point="sawyer_reach_env:SawyerReachXYEnv",
        max_episode_steps=None,  # the env truncates itself after max_episode_steps
    )
