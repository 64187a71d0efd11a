"""A copy of this folder's Python files, for tests that change a student file and rerun."""

import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent

# Problem "1" made a run of about two seconds, for experiments.py in a copy of the folder.
TINY_EXPERIMENTS = (
    "import sys, experiments; "
    "experiments.EXPERIMENTS['1'] = [experiments.RunSpec('bit_flip', 3, 2, 'final')]; "
    "sys.exit(experiments.main(['1', '--workers', '1', *sys.argv[1:]]))"
)


def copy_repo(destination: Path) -> Path:
    """Copy the top-level .py files (the student files and the given code) to ``destination``."""
    destination.mkdir(parents=True, exist_ok=True)
    for path in REPO.glob("*.py"):
        shutil.copy(path, destination / path.name)
    if (REPO / "expected_results.json").is_file():  # the bands of check_results.py
        shutil.copy(REPO / "expected_results.json", destination / "expected_results.json")
    return destination


def append_to(path: Path, text: str) -> None:
    """Add ``text`` at the end of the file ``path`` (new definitions there shadow the old)."""
    path.write_text(path.read_text() + "\n\n" + text)


def crash_in_reset(repo: Path, call: int, error: str) -> None:
    """Make the copy's BitFlipEnv raise ``error`` (an expression) in its ``call``-th reset: a
    crash injected through given code, whatever the student's files say. ``train`` resets once
    to seed the env, then once per episode."""
    append_to(repo / "bit_flip_env.py", (
        "_given_reset = BitFlipEnv.reset\n"
        "_RESETS = []\n\n\n"
        "def _crashing_reset(self, **kwargs):\n"
        "    _RESETS.append(1)\n"
        f"    if len(_RESETS) == {call}:\n"
        f"        raise {error}\n"
        "    return _given_reset(self, **kwargs)\n\n\n"
        "BitFlipEnv.reset = _crashing_reset\n"))


def run_python(folder: Path, *args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    """``python ARGS`` in ``folder``, output captured."""
    return subprocess.run([sys.executable, *args], cwd=folder, capture_output=True, text=True,
                          timeout=timeout)
