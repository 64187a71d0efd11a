"""What a run folder records about the code and the machine that made it, and how it ended.

``train`` writes a ``provenance`` entry into the run's ``config.json`` (and its checkpoint):

    status            "running", "complete", "interrupted" or "crashed"
    epochs_completed  epochs trained so far (of ``num_epochs``)
    error             for a crash, the exception's one line, e.g. "ValueError: ..."
    started, ended    UTC times, ISO 8601 ("ended" is None while running)
    student_code      {file: hash} of trainer.py and run_episode.py, the files you edit
    given_code        {file: hash} of the other .py files of this folder the run imported
    packages          versions of Python and of the packages the run uses

A code hash ignores comments, blank lines and spacing, so adding a comment does not make a run
stale. ``run_metrics.py`` reads these entries to choose which runs the tables and checks use.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import platform
import signal
import sys
import threading
import tokenize
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parent
STUDENT_FILES = ("trainer.py", "run_episode.py")
PACKAGES = ("torch", "numpy", "gymnasium", "mujoco", "tensorboard", "matplotlib")


def code_hash(path: Path) -> str:
    """A short SHA-256 of the file's Python tokens, without comments, blank lines and spacing.

    A file that does not tokenize (a syntax error) is hashed as raw bytes instead.
    """
    source = path.read_bytes()
    skipped = (tokenize.COMMENT, tokenize.NL, tokenize.ENCODING)
    try:
        tokens = [f"{token.type}:{token.string}"
                  for token in tokenize.tokenize(io.BytesIO(source).readline)
                  if token.type not in skipped]
        text = "\n".join(tokens).encode()
    except (tokenize.TokenError, SyntaxError):
        text = source
    return hashlib.sha256(text).hexdigest()[:16]


def student_code_hashes(folder: Path = REPO) -> dict[str, str]:
    """``{file: code_hash}`` of the student files in ``folder`` (absent files are left out)."""
    return {name: code_hash(folder / name) for name in STUDENT_FILES if (folder / name).is_file()}


def given_code_hashes(folder: Path = REPO) -> dict[str, str]:
    """``{file: code_hash}`` of the other .py files of ``folder`` that this process imported."""
    files = {}
    for module in list(sys.modules.values()):
        path = Path(getattr(module, "__file__", None) or "")
        # Some modules record a relative __file__ that is not a file of this folder: skip them.
        if (path.is_absolute() and path.suffix == ".py" and path.is_file()
                and path.resolve().parent == folder.resolve()):
            files[path.name] = path
    return {name: code_hash(files[name]) for name in sorted(set(files) - set(STUDENT_FILES))}


def package_versions() -> dict[str, str]:
    """The versions of Python and of ``PACKAGES`` ("absent" for a package not installed)."""
    versions = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "absent"
    return versions


def now() -> str:
    """The current UTC time, ISO 8601 to the second."""
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def new_provenance(num_epochs: int) -> dict[str, Any]:
    """The entry of a run that starts now, with the code of this folder."""
    return {
        "status": "running", "epochs_completed": 0, "num_epochs": num_epochs, "error": None,
        "started": now(), "ended": None, "student_code": student_code_hashes(),
        "given_code": given_code_hashes(), "packages": package_versions(),
        "platform": f"{platform.system()} {platform.machine()}",
    }


@contextlib.contextmanager
def interrupts_held() -> Iterator[None]:
    """Hold Ctrl-C (SIGINT) and SIGTERM back while the block runs and deliver them after it, so
    what the block records (an epoch's statistics and its TensorBoard scalars) is never cut in
    half. Outside the main thread, where Python cannot handle signals, it holds nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[tuple[int, Any]] = []
    previous = {}
    for number in (signal.SIGINT, signal.SIGTERM):
        handler = signal.getsignal(number)
        if handler is not None and handler != signal.SIG_IGN:
            previous[number] = handler
            signal.signal(number, lambda signum, frame: caught.append((signum, frame)))
    try:
        yield
    finally:
        for number, handler in previous.items():
            signal.signal(number, handler)
        if caught:
            signum, frame = caught[0]
            if callable(previous[signum]):
                previous[signum](signum, frame)  # Ctrl-C's handler raises KeyboardInterrupt
            else:
                signal.raise_signal(signum)  # the default action, as if it came now


# The TensorBoard tag of each statistic ``train`` logs per epoch (a field of ``EpochStats``).
SCALAR_TAGS = {
    "success_rate": "eval_metrics/success_rate",
    "total_reward": "eval_metrics/total_reward",
    "td_loss": "train_metrics/td_loss",
    "seconds": "timing/epoch_seconds",
    "env_steps": "timing/env_steps",
}


@dataclass
class EpochStats:
    """What ``train`` logs for one epoch."""

    epoch: int
    success_rate: float  # fraction of the epoch's episodes that reached their goal
    total_reward: float  # sum of the returns of the epoch's episodes
    td_loss: float  # mean TD loss of the epoch's gradient steps
    seconds: float  # wall time of the epoch
    env_steps: int  # environment steps taken since the start of training


class RunLog:
    """Everything ``train`` keeps of a run besides the learning itself.

    Used as ``with RunLog(...) as log:`` around the epochs, it writes ``config.json`` (the flags
    and the provenance: running, then complete, interrupted or crashed), the TensorBoard scalars
    of each epoch ``record`` is given, a progress bar (or a line every tenth of the run), and at
    the end, however the run ends, ``q_network.pt``. Ctrl-C ends the ``with`` block quietly, with
    ``interrupted`` set; any other error is recorded and raised.
    """

    def __init__(self, run_dir: Path, flags: dict[str, Any], num_epochs: int, model: Any, *,
                 log_interval: int = 1, progress: bool | None = None) -> None:
        self.run_dir = Path(run_dir)
        self.flags = flags
        self.num_epochs = num_epochs
        self.model = model
        self.log_interval = log_interval
        self.progress = sys.stderr.isatty() if progress is None else progress
        self.history: list[EpochStats] = []
        self.interrupted = False
        self.checkpoint_path = self.run_dir / "q_network.pt"
        self.provenance = new_provenance(num_epochs)
        self._print_every = max(1, num_epochs // 10)

    def __enter__(self) -> RunLog:
        from torch.utils.tensorboard import SummaryWriter
        from tqdm import tqdm

        self.run_dir.mkdir(parents=True, exist_ok=True)
        write_config(self.run_dir, self.flags, self.provenance)
        # Flushed every 10 s (not the default 120 s) so TensorBoard follows a run closely.
        self.writer = SummaryWriter(log_dir=str(self.run_dir), flush_secs=10)
        self.writer.add_text("flags", "\n".join(f"    {k}: {v}" for k, v in self.flags.items()))
        self.bar = tqdm(range(self.num_epochs), desc="epochs", disable=not self.progress,
                        dynamic_ncols=True)
        return self

    def epochs(self) -> Iterator[int]:
        """The epoch numbers 0, 1, ..., num_epochs - 1."""
        yield from self.bar

    def record(self, stats: EpochStats) -> None:
        """Keep one epoch's statistics, and log them as its scalars and progress say."""
        with interrupts_held():  # Ctrl-C waits: an epoch is logged whole
            self.history.append(stats)
            if stats.epoch % self.log_interval == 0 or stats.epoch == self.num_epochs - 1:
                for name, tag in SCALAR_TAGS.items():
                    self.writer.add_scalar(tag, getattr(stats, name), stats.epoch)
        done = len(self.history)
        if self.progress:
            self.bar.set_postfix(success=f"{stats.success_rate:.2f}",
                                 reward=f"{stats.total_reward:.1f}")
        elif done % self._print_every == 0:
            print(f"epoch {done}/{self.num_epochs}  success {stats.success_rate:.2f}  "
                  f"total reward {stats.total_reward:.1f}  td loss {stats.td_loss:.4f}",
                  flush=True)
        if done % self._print_every == 0:  # how far a run got, even if it is killed
            self.provenance["epochs_completed"] = done
            write_config(self.run_dir, self.flags, self.provenance)

    def __exit__(self, error_type: type[BaseException] | None, error: BaseException | None,
                 traceback: Any) -> bool:
        import torch

        if isinstance(error, KeyboardInterrupt):
            self.interrupted = True
            print(f"\ninterrupted after {len(self.history)} epochs", file=sys.stderr,
                  flush=True)
        elif error is not None:
            self.provenance["error"] = one_line(error)
        self.bar.close()
        if self.provenance["error"] is not None:
            status = "crashed"
        else:
            status = "complete" if len(self.history) == self.num_epochs else "interrupted"
        self.provenance.update(status=status, epochs_completed=len(self.history), ended=now())
        torch.save(
            {"q_network": self.model.state_dict(), "flags": self.flags,
             "epochs_completed": len(self.history),
             "history": [asdict(stats) for stats in self.history],
             "provenance": self.provenance},
            self.checkpoint_path,
        )
        write_config(self.run_dir, self.flags, self.provenance)
        self.writer.close()
        return self.interrupted  # True: Ctrl-C stops the run, it is not an error


def one_line(error: BaseException) -> str:
    """``Type: message`` on one line, as the last line of a traceback says it."""
    message = " ".join(str(error).split())
    return f"{type(error).__name__}: {message}" if message else type(error).__name__


def write_config(run_dir: Path, flags: dict[str, Any], provenance: dict[str, Any]) -> None:
    """Write ``config.json``: the flags, and the provenance under the key ``provenance``.

    Written to a temporary file first and renamed, so a reader never sees half a file.
    """
    temporary = run_dir / "config.json.tmp"
    temporary.write_text(json.dumps(flags | {"provenance": provenance}, indent=2) + "\n")
    temporary.replace(run_dir / "config.json")


def read_config(run_dir: Path) -> dict[str, Any] | None:
    """The run folder's ``config.json``, or None if it is missing or unreadable."""
    try:
        config = json.loads((run_dir / "config.json").read_text())
    except (OSError, ValueError):
        return None
    return config if isinstance(config, dict) else None


def provenance_of(config: dict[str, Any]) -> dict[str, Any]:
    """The ``provenance`` entry of a config ({} for a run made before runs recorded it)."""
    entry = config.get("provenance")
    return entry if isinstance(entry, dict) else {}


def code_difference(provenance: dict[str, Any], current: dict[str, str]) -> list[str]:
    """The student files whose recorded hash differs from ``current`` (all, if none recorded)."""
    recorded = provenance.get("student_code")
    if not isinstance(recorded, dict):
        return list(current)
    return [name for name in current if recorded.get(name) != current[name]]
