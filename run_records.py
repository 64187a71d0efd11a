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
stale. ``experiments.py``, ``plot_results.py`` and ``check_results.py`` read these entries.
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
from dataclasses import dataclass
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parent
STUDENT_FILES = ("trainer.py", "run_episode.py")
PACKAGES = ("torch", "numpy", "gymnasium", "mujoco", "tensorboard", "matplotlib")
STATUSES = ("running", "complete", "interrupted", "crashed")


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


# ---------------------------------------------------------------------------------------------
# Reading run folders: which to use, and why the others are left out.

# Flags that do not change what a run learns: runs differing only in these are the same
# configuration (and the seed is what tells the runs of one configuration apart).
NOT_CONFIGURATION = ("random_seed", "run_name", "log_dir", "device", "log_interval",
                     "provenance")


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
