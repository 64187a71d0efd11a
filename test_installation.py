"""Check that everything the assignment needs is installed and works on this machine.

    python test_installation.py

Prints ``Dependencies successfully installed!`` when every check passes; otherwise names each
failed check and exits with status 1.
"""

from __future__ import annotations

import importlib
import os
import sys
import tempfile
import traceback
from collections.abc import Callable

# MuJoCo picks its OpenGL backend when first imported; EGL renders headless on Linux (as in
# sawyer_reach_env.py), so choose it before the import check below loads mujoco.
if sys.platform.startswith("linux"):
    os.environ.setdefault("MUJOCO_GL", "egl")

REQUIRED_MODULES = (
    "numpy", "torch", "gymnasium", "tensorboard", "tqdm", "mujoco", "matplotlib", "PIL",
)


def check_python() -> str:
    version = sys.version_info
    if not (3, 11) <= version[:2] <= (3, 13):
        raise RuntimeError(f"Python {version.major}.{version.minor}: the pinned packages need "
                           "Python 3.11 to 3.13")
    return f"Python {version.major}.{version.minor}.{version.micro}"


def check_imports() -> str:
    versions = []
    for name in REQUIRED_MODULES:
        module = importlib.import_module(name)
        versions.append(f"{name} {getattr(module, '__version__', '?')}")
    return ", ".join(versions)


def check_bit_flip() -> str:
    from bit_flip_env import BitFlipEnv

    env = BitFlipEnv(num_bits=6)
    observation, _ = env.reset(seed=0)
    for action in range(6):
        observation, reward, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            break
    return f"6 bits, reward {reward}"


def check_sawyer() -> str:
    from sawyer_action_discretize import make_sawyer_reach_discrete

    env = make_sawyer_reach_discrete()
    observation, _ = env.reset(seed=0)
    for action in (1, 1, 3, 3):
        observation, reward, *_ = env.step(action)
    env.close()
    hand = [round(float(v), 3) for v in observation["observation"]]
    return f"hand at {hand}, reward {reward:.3f}"


def check_sawyer_render() -> str:
    """Render one frame; a missing OpenGL backend only disables GIFs, so it is reported apart."""
    import mujoco

    from sawyer_action_discretize import make_sawyer_reach_discrete

    backend = os.environ.get("MUJOCO_GL", "default")
    try:
        env = make_sawyer_reach_discrete(render_mode="rgb_array", width=64, height=64)
        env.reset(seed=0)
        frame = env.render()
        env.close()
    except (mujoco.FatalError, RuntimeError, OSError) as error:
        return f"skipped: no OpenGL backend for MuJoCo (MUJOCO_GL={backend}): {error}"
    return f"frame {frame.shape} with MUJOCO_GL={backend}"


def check_gradient_step() -> str:
    import torch

    from q_network import QNetwork

    net = QNetwork(input_dim=12, num_actions=6)
    optimizer = torch.optim.Adam(net.parameters(), lr=1e-3)
    loss = net(torch.rand(128, 12)).pow(2).mean()
    optimizer.zero_grad()
    loss.backward()
    optimizer.step()
    return f"loss {loss.item():.4f}"


def check_tensorboard() -> str:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    from torch.utils.tensorboard import SummaryWriter

    with tempfile.TemporaryDirectory() as folder:
        writer = SummaryWriter(log_dir=folder)
        writer.add_scalar("check/value", 1.5, 0)
        writer.close()
        events = EventAccumulator(folder)
        events.Reload()
        value = events.Scalars("check/value")[0].value
    if value != 1.5:
        raise RuntimeError(f"read back {value}, wrote 1.5")
    return "wrote and read back one scalar"


def check_figures() -> str:
    """Draw a plot to PNG without a display (as plot_results.py does) and write a GIF from it
    with pillow (as record_video.py does)."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt
    from PIL import Image

    with tempfile.TemporaryDirectory() as folder:
        figure, axes = plt.subplots(figsize=(2, 2))
        axes.plot([0, 1, 2], [0.0, 0.5, 1.0])
        figure.savefig(f"{folder}/plot.png")
        plt.close(figure)
        with Image.open(f"{folder}/plot.png") as image:
            frame = image.convert("RGB")
        mirrored = frame.transpose(Image.Transpose.FLIP_LEFT_RIGHT)
        frame.save(f"{folder}/plot.gif", save_all=True, append_images=[mirrored], duration=50)
        with Image.open(f"{folder}/plot.gif") as gif:
            frames = gif.n_frames
    return f"{frame.width}x{frame.height} PNG, GIF of {frames} frames"


CHECKS: list[tuple[str, Callable[[], str]]] = [
    ("Python version", check_python),
    ("imports", check_imports),
    ("bit flip environment", check_bit_flip),
    ("Sawyer reach environment", check_sawyer),
    ("Sawyer rendering", check_sawyer_render),
    ("gradient step", check_gradient_step),
    ("TensorBoard event file", check_tensorboard),
    ("figures (matplotlib and pillow)", check_figures),
]


def main() -> int:
    failed = []
    for name, check in CHECKS:
        try:
            detail = check()
        except Exception as error:  # report every failure, not just the first
            failed.append(name)
            print(f"FAILED  {name}: {type(error).__name__}: {error}")
            if os.environ.get("VERBOSE"):
                traceback.print_exc()
        else:
            print(f"ok      {name}: {detail}")
    if failed:
        print(f"\nMissing or broken: {', '.join(failed)}. "
              "Run `pip install -r requirements.txt` in this environment "
              "(VERBOSE=1 shows the tracebacks).")
        return 1
    print("\nDependencies successfully installed!")
    return 0


if __name__ == "__main__":
    sys.exit(main())
