"""Run folders and the numbers of a run: which folders to use, their scalars, and their metrics.

A run folder is one that ``main.py`` wrote: ``config.json`` and TensorBoard event files.
``experiments.py``'s summary, ``check_results.py``, ``plot_results.py`` and the bands of
``expected_results.json`` all choose run folders and compute a run's numbers here, so every
number you see for a run is the same wherever you see it. A run is summed up by three numbers
(``RunMetrics``):

- ``success``: the success rate averaged over the last 50 epochs;
- ``reward``: the total reward averaged over the last 50 epochs;
- ``first_090``: the first epoch (counted from 0) whose 50-epoch running mean of the success
  rate (that epoch and the 49 before it) reaches 0.9, or None if none does. A running mean,
  not one epoch: one lucky epoch at 0.9 says little about a run.

    >>> first_epoch_running_mean_reaches([0.0] * 10 + [1.0] * 60)
    54
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from config import DEFAULTS, NOT_CONFIGURATION
from run_records import (
    SCALAR_TAGS,
    code_difference,
    provenance_of,
    read_config,
    student_code_hashes,
)

LAST_EPOCHS = 50  # success and reward are averaged over this many last epochs
WINDOW = 50  # first_090 is about the running mean over this many epochs
LEVEL = 0.9
SUCCESS_TAG = SCALAR_TAGS["success_rate"]
REWARD_TAG = SCALAR_TAGS["total_reward"]
# The column heading of each metric, in every table that shows it.
HEADINGS = {
    "success": f"success, mean of last {LAST_EPOCHS} epochs",
    "first_090": f"first epoch whose {WINDOW}-epoch mean success ≥ {LEVEL}",
    "reward": f"total reward, mean of last {LAST_EPOCHS} epochs",
}
# The flags that the handout's runs differ in; any other flag set unlike main.py's default
# makes a run of its own kind (``other_flags``).
HANDOUT_FLAGS = ("env", "num_bits", "num_epochs", "her_type")


# ---------------------------------------------------------------------------------------------
# The metrics of a run.

@dataclass(frozen=True)
class RunMetrics:
    """The three numbers of a run (see the module's docstring)."""

    success: float
    reward: float
    first_090: int | None

    def to_dict(self) -> dict[str, Any]:
        """``{"success": ..., "reward": ..., "first_090": ...}``."""
        return asdict(self)


def first_epoch_running_mean_reaches(success: Sequence[float], level: float = LEVEL,
                                     window: int = WINDOW) -> int | None:
    """The first epoch e (counted from 0, e >= window - 1) whose mean success rate over epochs
    e - window + 1 .. e is at least ``level``, or None if there is none."""
    for end in range(window, len(success) + 1):
        # 1e-9: 45 of 50 epochs at 1.0 is exactly 0.9, whatever the rounding of the sum.
        if sum(success[end - window:end]) / window >= level - 1e-9:
            return end - 1
    return None


def run_metrics(success: Sequence[float], reward: Sequence[float]) -> RunMetrics:
    """The ``RunMetrics`` of the per-epoch success rates and total rewards, in epoch order.

    Raises ``ValueError`` if no epoch was logged.
    """
    if not len(success) or not len(reward):
        raise ValueError("no epochs logged")
    last_success = list(success[-LAST_EPOCHS:])
    last_reward = list(reward[-LAST_EPOCHS:])
    return RunMetrics(success=sum(last_success) / len(last_success),
                      reward=sum(last_reward) / len(last_reward),
                      first_090=first_epoch_running_mean_reaches(list(success)))


def values_in_epoch_order(scalars: dict[str, tuple[Any, Any]], tag: str) -> list[float]:
    """The values of one tag of ``load_scalars``, sorted by epoch."""
    epochs, values = scalars[tag]
    return [float(values[i]) for i in sorted(range(len(epochs)), key=lambda i: epochs[i])]


def scalar_series(run_dir: Path) -> dict[str, list[float]]:
    """``tag -> values`` in epoch order, of every scalar the run logged."""
    scalars = load_scalars(run_dir)
    return {tag: values_in_epoch_order(scalars, tag) for tag in scalars}


def metrics_of_folder(run_dir: Path) -> RunMetrics:
    """The ``RunMetrics`` of a run folder, from its TensorBoard scalars.

    Raises ``ValueError`` (one line) if the folder logged no success rate or total reward.
    """
    scalars = load_scalars(run_dir)
    if SUCCESS_TAG not in scalars or REWARD_TAG not in scalars:
        raise ValueError(f"{run_dir}: no {SUCCESS_TAG} or {REWARD_TAG} in its TensorBoard "
                         "events (did the run stop before its first epoch?)")
    return run_metrics(values_in_epoch_order(scalars, SUCCESS_TAG),
                       values_in_epoch_order(scalars, REWARD_TAG))


def load_scalars(run_dir: Path) -> dict[str, tuple[Any, Any]]:
    """Every scalar of the run's TensorBoard event files, ``tag -> (epochs, values)`` arrays."""
    import numpy as np
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(run_dir), size_guidance={"scalars": 0})  # 0: keep every point
    events.Reload()
    scalars = {}
    for tag in events.Tags()["scalars"]:
        points = events.Scalars(tag)
        scalars[tag] = (np.array([p.step for p in points]), np.array([p.value for p in points]))
    return scalars


def other_flags(config: dict[str, Any]) -> list[str]:
    """``flag=value`` for each setting of a config.json that differs from main.py's default,
    besides the ``HANDOUT_FLAGS`` and the settings that do not change what a run learns."""
    defaults = DEFAULTS.to_dict()
    return [f"{key}={value}" for key, value in sorted(config.items())
            if key in defaults and key not in HANDOUT_FLAGS and key not in NOT_CONFIGURATION
            and defaults[key] != value]


# ---------------------------------------------------------------------------------------------
# Reading run folders: which to use, and why the others are left out.

@dataclass
class RunFolder:
    """A folder with a ``config.json``: its flags, its provenance and whether to use it."""

    path: Path
    config: dict[str, Any]
    state: str  # "current", "stale", "crashed", "unfinished"
    reason: str  # why a run that is not "current" is left out, for the user

    @property
    def provenance(self) -> dict[str, Any]:
        return provenance_of(self.config)

    @property
    def seed(self) -> Any:
        return self.config.get("random_seed")

    @property
    def configuration(self) -> str:
        """The flags that make the run what it is, as one comparable string."""
        kept = {k: v for k, v in self.config.items() if k not in NOT_CONFIGURATION}
        return json.dumps(kept, sort_keys=True)

    @property
    def started(self) -> str:
        """When it started (ISO time, or the config's modification time): to find the newest."""
        started = self.provenance.get("started")
        if isinstance(started, str):
            return started
        try:
            mtime = (self.path / "config.json").stat().st_mtime
        except OSError:
            return ""
        return datetime.fromtimestamp(mtime, timezone.utc).isoformat(timespec="seconds")


def classify(path: Path, config: dict[str, Any], current: dict[str, str]) -> RunFolder:
    """Whether the run in ``path`` finished, and with the student code ``current``."""
    provenance = provenance_of(config)
    status = provenance.get("status")
    done = provenance.get("epochs_completed")
    total = provenance.get("num_epochs", config.get("num_epochs"))
    if not provenance:
        return RunFolder(path, config, "stale", "made before runs recorded their code")
    if status == "crashed":
        return RunFolder(path, config, "crashed",
                         f"crashed at epoch {done} of {total} ({provenance.get('error')})")
    if status == "interrupted":
        return RunFolder(path, config, "unfinished", f"interrupted at epoch {done} of {total}")
    if status != "complete":
        return RunFolder(path, config, "unfinished",
                         f"unfinished at epoch {done} of {total} (still running, or killed)")
    changed = code_difference(provenance, current)
    if changed:
        return RunFolder(path, config, "stale",
                         f"made with another {' and '.join(changed)}")
    return RunFolder(path, config, "current", "")


def find_run_folders(folder: Path) -> list[Path]:
    """Run folders in ``folder``: itself if it holds a config.json, else every one below it."""
    if (folder / "config.json").is_file():
        return [folder]
    return sorted(path.parent for path in folder.rglob("config.json"))


def choose_runs(paths: list[Path], current: dict[str, str] | None = None,
                any_code: bool = False) -> tuple[list[RunFolder], list[RunFolder]]:
    """``(chosen, left_out)``: per configuration and seed the newest complete run made with the
    student code ``current`` (default: this folder's); every other run, with its reason.

    ``any_code`` also accepts complete runs made with other student code. A seed is never used
    twice: an older run of the same configuration and seed is left out.
    """
    current = student_code_hashes() if current is None else current
    usable: dict[tuple[str, str], list[RunFolder]] = {}
    left_out = []
    for path in paths:
        config = read_config(path)
        if config is None:
            left_out.append(RunFolder(path, {}, "unfinished", "no readable config.json"))
            continue
        run = classify(path, config, current)
        if run.state == "current" or (any_code and run.state == "stale"):
            usable.setdefault((run.configuration, json.dumps(run.seed)), []).append(run)
        else:
            left_out.append(run)
    chosen = []
    for runs in usable.values():
        runs.sort(key=lambda run: (run.started, str(run.path)), reverse=True)
        chosen.append(runs[0])
        for older in runs[1:]:
            older.reason = f"an older run of the same configuration and seed as {runs[0].path}"
            left_out.append(older)
    return sorted(chosen, key=lambda run: str(run.path)), left_out
