"""Train goal-conditioned DQN, with or without Hindsight Experience Replay, from the command line.

    python main.py --env bit_flip --num_bits 15 --num_epochs 500 --her_type final

Each run writes TensorBoard events, ``config.json`` and the trained ``q_network.pt`` to its own
folder under ``--log_dir``; watch the runs with ``tensorboard --logdir logs``. The flags, their
defaults and what they accept are ``config.TrainConfig``'s fields.
"""

from __future__ import annotations

import shutil
import signal
import sys
from pathlib import Path
from typing import TYPE_CHECKING, NoReturn

import gymnasium as gym

import command_line
from config import TrainConfig, parse_config
from run_metrics import LAST_EPOCHS, run_metrics

if TYPE_CHECKING:
    from trainer import TrainResult


def fail(message: str) -> NoReturn:
    command_line.fail("main.py", message)


def check_device(name: str) -> None:
    import torch

    try:
        device = torch.device(name)
    except RuntimeError:
        fail(f"argument --device: unknown device {name!r}")
    if device.type == "cuda" and not torch.cuda.is_available():
        fail(f"argument --device: {name!r} requested but CUDA is not available")
    if device.type == "mps" and not torch.backends.mps.is_available():
        fail(f"argument --device: {name!r} requested but MPS is not available")


def make_run_dir(log_dir: str, run_name: str) -> Path:
    """Create a new, empty run folder; a folder that exists already gets a numbered sibling."""
    if any(char in run_name for char in '<>:"/\\|?*'):
        fail(f"argument --run_name: {run_name!r} contains a character not allowed in a folder name")
    parent = Path(log_dir)
    try:
        parent.mkdir(parents=True, exist_ok=True)
        candidate = parent / run_name
        suffix = 1
        while True:
            try:
                candidate.mkdir()
                break
            except FileExistsError:
                suffix += 1
                candidate = parent / f"{run_name}_{suffix}"
        probe = candidate / ".write_test"
        probe.write_text("")
        probe.unlink()
    except OSError as error:
        fail(f"argument --log_dir: cannot write to {str(parent)!r}: {error.strerror or error}")
    return candidate


def make_env(config: TrainConfig) -> gym.Env:
    """The environment of ``config.env``; MuJoCo is imported only for sawyer_reach."""
    if config.env == "bit_flip":
        from bit_flip_env import BitFlipEnv

        return BitFlipEnv(num_bits=config.num_bits)
    try:
        from sawyer_action_discretize import make_sawyer_reach_discrete
    except ImportError as error:
        fail(f"--env sawyer_reach needs MuJoCo ({error}); install it with "
             "pip install -r requirements.txt")
    return make_sawyer_reach_discrete()


def stop_like_ctrl_c(signum: int, frame: object) -> None:
    """On ``kill`` (SIGTERM), stop as on Ctrl-C: the model is saved and the logs flushed."""
    raise KeyboardInterrupt


def remove_if_no_epoch(run_dir: Path) -> None:
    """Delete the folder of a run that ended before its first epoch, so its name stays free.

    A run that trained at least one epoch keeps its folder, which config.json marks crashed or
    interrupted.
    """
    from run_records import provenance_of, read_config

    config = read_config(run_dir)
    if config is not None and provenance_of(config).get("epochs_completed", 0) > 0:
        return
    shutil.rmtree(run_dir, ignore_errors=True)
    print(f"removed {run_dir}: the run stopped before its first epoch", file=sys.stderr,
          flush=True)


def run_training(config: TrainConfig, env: gym.Env, run_dir: Path) -> TrainResult:
    """Call ``train``; trainer.py is imported here, so that an error in it (a syntax error, say)
    is one that removes the new run folder."""
    from trainer import configure_torch, train

    configure_torch(config.device)
    return train(env, run_dir, config, steps_per_episode=config.steps_per_episode(),
                 buffer_dtype=config.buffer_dtype())


def main(argv: list[str] | None = None) -> int:
    """``main.py``: parse the flags (``sys.argv`` if ``argv`` is None) and train."""
    return run(parse_config(argv))


def run(config: TrainConfig) -> int:
    """Train as ``config`` says into a new run folder; the exit status (130: interrupted)."""
    check_device(config.device)
    if config.q_network.startswith("bitwise") and config.env != "bit_flip":
        fail(f"argument --q_network: {config.q_network} scores one action per bit; "
             "bit_flip only")
    env = make_env(config)
    run_dir = make_run_dir(config.log_dir, config.run_name_or_default())
    print(f"run folder: {run_dir}", flush=True)
    try:
        result = run_training(config, env, run_dir)
    except BaseException:  # a crash, or Ctrl-C before train() began
        remove_if_no_epoch(run_dir)
        raise
    if not result.history:  # interrupted during the first epoch: nothing worth keeping
        remove_if_no_epoch(run_dir)
        return 130
    metrics = run_metrics([s.success_rate for s in result.history],
                          [s.total_reward for s in result.history])
    print(f"last {min(len(result.history), LAST_EPOCHS)} epochs: success rate "
          f"{metrics.success:.3f}, total reward {metrics.reward:.1f}")
    print(f"saved {result.checkpoint_path}; view with: tensorboard --logdir {config.log_dir}")
    return 130 if result.interrupted else 0


if __name__ == "__main__":
    signal.signal(signal.SIGTERM, stop_like_ctrl_c)
    try:
        sys.exit(main())
    except KeyboardInterrupt:  # Ctrl-C before training started: nothing to save
        print("\ninterrupted", file=sys.stderr)
        sys.exit(130)
