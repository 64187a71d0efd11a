"""Time the handout's runs and report what they reach: a benchmark that prints numbers.

    python -m research.benchmark                  # the bit-flip runs of the handout
    python -m research.benchmark --suite sawyer   # Sawyer env speed and the two Sawyer runs
    python -m research.benchmark --suite profile  # where the time of one epoch goes
    python -m research.benchmark --suite large    # 50 bits: time until success >= 0.9
    python -m research.benchmark --suite all

Each run is a separate ``main.py`` process, so its wall time and peak memory are its own. For
each run it prints: wall seconds, mean epoch seconds over the first and the last 20 epochs (the
epoch time must not grow as the replay buffer fills), peak resident memory, and the run's
``run_metrics.RunMetrics`` (the numbers ``check_results.py`` checks). Run it on an otherwise
idle machine.
"""

from __future__ import annotations

import contextlib
import io
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from command_line import OneLineErrorParser
from config import TrainConfig
from run_metrics import (
    HEADINGS,
    REWARD_TAG,
    SUCCESS_TAG,
    first_epoch_running_mean_reaches,
    run_metrics,
    scalar_series,
)

REPO = Path(__file__).resolve().parent.parent

BIT_FLIP_RUNS = [
    (6, 250, "no_hindsight"), (6, 250, "final"),
    (15, 500, "no_hindsight"), (15, 500, "final"), (15, 500, "random"), (15, 500, "future"),
    (25, 1000, "no_hindsight"), (25, 1000, "final"),
]
SAWYER_RUNS = [(1000, "no_hindsight"), (1000, "final")]


def run_main(flags: list[str], log_dir: Path, seed: int) -> dict[str, float]:
    """Run ``main.py`` with ``flags``; return its wall time, peak RSS and logged results."""
    command = [sys.executable, "main.py", *flags, "--seed", str(seed), "--log_dir", str(log_dir),
               "--run_name", "run"]
    start = time.perf_counter()
    process = subprocess.Popen(command, cwd=REPO, stdout=subprocess.DEVNULL,
                               stderr=subprocess.PIPE, text=True)
    _, status, usage = os.wait4(process.pid, 0)
    wall = time.perf_counter() - start
    if status != 0:
        raise RuntimeError(f"{' '.join(command)} failed: {process.stderr.read()}")
    scalars = scalar_series(log_dir / "run")
    epoch_seconds = scalars["timing/epoch_seconds"]
    metrics = run_metrics(scalars[SUCCESS_TAG], scalars[REWARD_TAG])
    return {
        "wall_s": wall,
        "first_epochs_s": sum(epoch_seconds[:20]) / len(epoch_seconds[:20]),
        "last_epochs_s": sum(epoch_seconds[-20:]) / len(epoch_seconds[-20:]),
        # ru_maxrss is in kilobytes on Linux and in bytes on macOS.
        "peak_rss_mb": usage.ru_maxrss / (1024 if sys.platform != "darwin" else 1024**2),
        "success": metrics.success,
        "total_reward": metrics.reward,
        "first_epoch_090": metrics.first_090,
    }


def time_to_success(flags: list[str], seed: int) -> str:
    """When the run's 50-epoch mean success rate first reaches 0.9 (``RunMetrics.first_090``):
    the epoch and the wall time from the start of ``main.py`` to the end of that epoch."""
    with tempfile.TemporaryDirectory() as log_dir:
        result = run_main(flags, Path(log_dir), seed)
        scalars = scalar_series(Path(log_dir) / "run")
    epoch_seconds = scalars["timing/epoch_seconds"]
    startup = result["wall_s"] - sum(epoch_seconds)  # imports, set-up and the final save
    first = first_epoch_running_mean_reaches(scalars[SUCCESS_TAG])
    if first is None:
        return (f"{HEADINGS['first_090']}: never ({HEADINGS['success']}: "
                f"{result['success']:.3f}; run {result['wall_s']:.1f} s)")
    reached = startup + sum(epoch_seconds[:first + 1])
    return (f"{HEADINGS['first_090']}: {first}, {reached:.1f} s after start (whole run "
            f"{result['wall_s']:.1f} s, peak RSS {result['peak_rss_mb']:.0f} MB)")


def large_suite(seed: int) -> None:
    flags = ["--num_bits", "50", "--num_epochs", "1500", "--her_type", "future"]
    print(f"main.py {' '.join(flags)} (the assignment's defaults otherwise):")
    print("  " + time_to_success(flags, seed), flush=True)


def print_header() -> None:
    print(f"| run | wall s | epoch s (first 20 / last 20) | peak RSS MB | {HEADINGS['success']} "
          f"| {HEADINGS['reward']} | {HEADINGS['first_090']} |")
    print("|---|---|---|---|---|---|---|")


def print_row(name: str, result: dict[str, float]) -> None:
    first = result["first_epoch_090"]
    print(f"| {name} | {result['wall_s']:.1f} | {result['first_epochs_s'] * 1000:.1f} ms / "
          f"{result['last_epochs_s'] * 1000:.1f} ms | {result['peak_rss_mb']:.0f} | "
          f"{result['success']:.3f} | {result['total_reward']:.1f} | "
          f"{'never' if first is None else first} |", flush=True)


def bit_flip_suite(seed: int) -> None:
    print_header()
    for num_bits, num_epochs, her_type in BIT_FLIP_RUNS:
        with tempfile.TemporaryDirectory() as log_dir:
            flags = ["--env", "bit_flip", "--num_bits", str(num_bits),
                     "--num_epochs", str(num_epochs), "--her_type", her_type]
            print_row(f"bit_flip {num_bits} bits, {num_epochs} epochs, {her_type}",
                      run_main(flags, Path(log_dir), seed))


def sawyer_suite(seed: int) -> None:
    from research.sawyer_speed import measure_steps_per_second

    rate = measure_steps_per_second(num_steps=20_000, seed=seed)
    print(f"Sawyer reach (discrete wrapper), random actions: {rate:,.0f} env steps/s\n")
    print_header()
    for num_epochs, her_type in SAWYER_RUNS:
        with tempfile.TemporaryDirectory() as log_dir:
            flags = ["--env", "sawyer_reach", "--num_epochs", str(num_epochs),
                     "--her_type", her_type]
            print_row(f"sawyer_reach, {num_epochs} epochs, {her_type}",
                      run_main(flags, Path(log_dir), seed))


class _Stopwatch:
    """Accumulates the wall time spent in the functions it wraps, per category."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}

    def wrap(self, category: str, function):
        def timed(*args, **kwargs):
            start = time.perf_counter()
            try:
                return function(*args, **kwargs)
            finally:
                self.seconds[category] = (
                    self.seconds.get(category, 0.0) + time.perf_counter() - start
                )

        return timed


def profile_training(env, steps_per_episode: int, num_epochs: int, seed: int,
                     buffer_dtype: str) -> dict[str, float]:
    """Milliseconds per epoch in each part of ``trainer.train``, HER future.

    The parts are timed by wrapping the functions ``train`` calls (the env's step, the
    Q-network's forward, ``update_replay_buffer``, the buffer's ``sample``,
    ``optimize_q_network``), so this profiles the real training loop, not a copy of it.
    """
    import torch

    import trainer
    from q_network import QNetwork
    from replay_buffer import ReplayBuffer

    stopwatch = _Stopwatch()

    class TimedQNetwork(QNetwork):
        def forward(self, state_and_goal: torch.Tensor) -> torch.Tensor:
            if state_and_goal.shape[0] != 1:  # minibatches: part of the gradient steps
                return super().forward(state_and_goal)
            return stopwatch.wrap("acting forward", super().forward)(state_and_goal)

    class TimedReplayBuffer(ReplayBuffer):
        def sample(self, batch_size: int):
            return stopwatch.wrap("sampling", super().sample)(batch_size)

    def build_timed_q_network(kind: str, state_dim: int, num_actions: int,
                              hidden_dim: int) -> QNetwork:
        return TimedQNetwork(2 * state_dim, num_actions, hidden_dim)  # the "mlp" kind

    env.step = stopwatch.wrap("env step", env.step)
    originals = {name: getattr(trainer, name) for name in
                 ("build_q_network", "ReplayBuffer", "run_episode", "update_replay_buffer",
                  "optimize_q_network")}
    trainer.build_q_network, trainer.ReplayBuffer = build_timed_q_network, TimedReplayBuffer
    trainer.run_episode = stopwatch.wrap("run_episode", originals["run_episode"])
    trainer.update_replay_buffer = stopwatch.wrap("relabel + buffer writes",
                                                  originals["update_replay_buffer"])
    trainer.optimize_q_network = stopwatch.wrap("optimize", originals["optimize_q_network"])
    try:
        with tempfile.TemporaryDirectory() as run_dir, contextlib.redirect_stdout(io.StringIO()):
            config = TrainConfig(num_epochs=num_epochs, her_type="future", random_seed=seed)
            result = trainer.train(env, run_dir, config, steps_per_episode=steps_per_episode,
                                   buffer_dtype=buffer_dtype, progress=False)
        # The epochs' own time: leaves out the set-up before the first epoch.
        total = sum(stats.seconds for stats in result.history)
    finally:
        for name, original in originals.items():
            setattr(trainer, name, original)

    seconds = stopwatch.seconds
    parts = {
        "env step": seconds["env step"],
        "acting forward": seconds["acting forward"],
        "rest of run_episode": seconds["run_episode"] - seconds["env step"]
        - seconds["acting forward"],
        "relabel + buffer writes": seconds["relabel + buffer writes"],
        "sampling": seconds["sampling"],
        "gradient steps": seconds["optimize"] - seconds["sampling"],
    }
    parts["other"] = total - sum(parts.values())
    return {name: 1000 * value / num_epochs for name, value in parts.items()}


def profile_suite(seed: int, num_epochs: int = 200) -> None:
    from bit_flip_env import BitFlipEnv

    setups = [(f"bit_flip {n} bits", lambda n=n: (BitFlipEnv(n), TrainConfig(num_bits=n)))
              for n in (15, 25, 50)]
    try:
        from sawyer_action_discretize import make_sawyer_reach_discrete

        setups.append(("sawyer_reach", lambda: (make_sawyer_reach_discrete(),
                                                TrainConfig(env="sawyer_reach"))))
    except ImportError:
        print("(MuJoCo not installed: Sawyer skipped)")
    print(f"Milliseconds per epoch, HER future, mean over the first {num_epochs} epochs:\n")
    rows = []
    for name, make in setups:
        env, setting = make()  # the episode length and buffer dtype main.py would use
        rows.append((name, profile_training(env, setting.steps_per_episode(), num_epochs, seed,
                                            setting.buffer_dtype())))
    parts = list(rows[0][1])
    print("| run | " + " | ".join(parts) + " | total |")
    print("|---" * (len(parts) + 2) + "|")
    for name, result in rows:
        cells = " | ".join(f"{result[part]:.1f}" for part in parts)
        print(f"| {name} | {cells} | {sum(result.values()):.1f} |", flush=True)


def main() -> int:
    parser = OneLineErrorParser(prog="python -m research.benchmark",
                                description=__doc__.splitlines()[0])
    parser.add_argument("--suite", choices=("bit_flip", "sawyer", "profile", "large", "all"),
                        default="bit_flip")
    parser.add_argument("--seed", type=int, default=42)
    args = parser.parse_args()
    print(f"python {sys.version.split()[0]}, {os.cpu_count()} CPUs, seed {args.seed}\n")
    if args.suite in ("bit_flip", "all"):
        bit_flip_suite(args.seed)
        print()
    if args.suite in ("sawyer", "all"):
        sawyer_suite(args.seed)
        print()
    if args.suite in ("profile", "all"):
        profile_suite(args.seed)
        print()
    if args.suite in ("large", "all"):
        large_suite(args.seed)
    return 0


if __name__ == "__main__":
    sys.exit(main())
