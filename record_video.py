"""Write a GIF of a trained Sawyer reach policy acting greedily.

    python record_video.py logs/experiments/sawyer_reach_final_seed42
    python record_video.py logs/sawyer_reach_final_seed42 --episodes 5 --out reach.gif

Reads ``q_network.pt`` from the run folder that ``main.py`` wrote, plays a few greedy episodes
with your ``run_episode`` while the goal marker is visible, and writes the GIF (by default into
the run folder). Rendering uses MuJoCo's offscreen renderer: headless through EGL on Linux, the
native OpenGL elsewhere.
"""

from __future__ import annotations

import sys
from pathlib import Path

import gymnasium as gym
import numpy as np

from command_line import OneLineErrorParser, fail, integer_at_least
from experiments import no_such_folder

PROG = "record_video.py"


class FrameRecorder(gym.Wrapper):
    """Passes every call through to ``env`` and keeps the frame rendered after each reset and
    each step, so that any episode loop (here ``run_episode``) also films the episode."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.frames: list[np.ndarray] = []

    def reset(self, **kwargs):
        result = self.env.reset(**kwargs)
        self.frames.append(self.env.render())
        return result

    def step(self, action):
        result = self.env.step(action)
        self.frames.append(self.env.render())
        return result


def record_episodes(env: gym.Env, q_net, num_episodes: int) -> tuple[list[np.ndarray], int]:
    """Greedy episodes of ``q_net``, played by ``run_episode``, as a list of RGB frames of shape
    ``(height, width, 3)``, and how many of the episodes reached their goal."""
    from run_episode import run_episode

    recorder = FrameRecorder(env)
    successes = 0
    for _ in range(num_episodes):
        _, _, succeeded = run_episode(recorder, q_net, env.max_episode_steps)
        successes += int(succeeded)
    return recorder.frames, successes


def save_gif(frames: list[np.ndarray], path: Path, fps: float) -> None:
    from PIL import Image

    images = [Image.fromarray(frame) for frame in frames]
    images[0].save(path, save_all=True, append_images=images[1:],
                   duration=round(1000 / fps), loop=0, optimize=True)


def main() -> int:
    parser = OneLineErrorParser(prog=PROG, description="GIF of a trained Sawyer reach policy.")
    parser.add_argument("run_dir", type=Path, help="run folder holding q_network.pt")
    parser.add_argument("--episodes", type=integer_at_least(1), default=3,
                        help="greedy episodes to record")
    parser.add_argument("--seed", type=int, default=0, help="seeds the goals of the episodes")
    parser.add_argument("--size", type=integer_at_least(1), default=320,
                        help="frame width and height, pixels")
    parser.add_argument("--camera", choices=("perspective", "top"), default="perspective")
    parser.add_argument("--out", type=Path, default=None,
                        help="GIF path (default: RUN_DIR/sawyer_reach.gif)")
    args = parser.parse_args()
    if not args.run_dir.is_dir():
        fail(PROG, no_such_folder(args.run_dir))

    from q_network import load_checkpoint

    try:
        q_net, checkpoint = load_checkpoint(args.run_dir)
    except ValueError as error:
        fail(PROG, str(error))
    flags = checkpoint["flags"]
    if flags.get("env") != "sawyer_reach":
        fail(PROG, f"{args.run_dir} is a {flags.get('env')!r} run; only sawyer_reach can be "
                   "rendered")

    # sawyer_action_discretize chooses MuJoCo's OpenGL backend, so it is imported before mujoco.
    from sawyer_action_discretize import make_sawyer_reach_discrete  # isort: skip

    import mujoco
    try:
        env = make_sawyer_reach_discrete(render_mode="rgb_array", width=args.size,
                                         height=args.size, camera=args.camera)
        env.reset(seed=args.seed)
        env.render()
    except (mujoco.FatalError, RuntimeError) as error:
        fail(PROG, f"cannot render: no OpenGL backend for MuJoCo ({error})")

    frames, successes = record_episodes(env, q_net, args.episodes)
    env.close()

    out = args.out or args.run_dir / "sawyer_reach.gif"
    save_gif(frames, out, fps=env.metadata["render_fps"])
    print(f"{successes} of {args.episodes} episodes reached the goal; wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
