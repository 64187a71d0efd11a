"""Which files of the repository make up the assignment (the handout and the grader's workspace).

The files git tracks, less the course tooling, the research scripts, CI and the tests of the
tooling. Without git (for example in the unpacked autograder) the folder is walked instead,
skipping the usual caches, virtual environments and build outputs.
"""

from __future__ import annotations

import fnmatch
import os
import subprocess
from pathlib import Path

# Never part of the handout: the course tooling, the research scripts with their notes and
# reference figures, CI and build outputs (the tooling's own tests are in course/tests/).
EXCLUDED = (
    "course/*", "research/*", ".ci/*", "dist/*", "logs/*", "runs/*", "handout/*", ".git/*",
    ".github/*",
)
# Skipped when walking a folder without git (what .gitignore would skip).
SKIPPED_NAMES = {
    ".git", "__pycache__", ".pytest_cache", ".ruff_cache", ".venv", "venv", ".venv-ci",
    ".mypy_cache", ".DS_Store",
}
# Present only in the unpacked autograder, never copied into a grading workspace.
AUTOGRADER_FILES = ("setup.sh", "run_autograder")


def _git_files(root: Path, *selection: str) -> list[str] | None:
    try:
        listing = subprocess.run(
            ["git", "ls-files", "-z", *selection],
            cwd=root, capture_output=True, check=True, timeout=60,
        ).stdout
    except (OSError, subprocess.SubprocessError):
        return None
    return [name for name in listing.decode("utf-8").split("\0") if name]


def _walked_files(root: Path) -> list[str]:
    found = []
    for folder, subfolders, files in os.walk(root):
        subfolders[:] = [name for name in subfolders if name not in SKIPPED_NAMES]
        for name in files:
            if name in SKIPPED_NAMES or name.endswith((".pyc", ".pyo")):
                continue
            found.append((Path(folder) / name).relative_to(root).as_posix())
    return found


def project_files(root: Path) -> list[str]:
    """Relative POSIX paths of the assignment's files under ``root``, sorted."""
    names = _git_files(root, "--cached") if (root / ".git").exists() else None
    if names is None:
        names = _walked_files(root)
    return _assignment_files(root, names)


def untracked_files(root: Path) -> list[str]:
    """Files of the assignment's folders that git does not track (and does not ignore): they are
    left out of the handout and the autograder, which the builders say."""
    if not (root / ".git").exists():
        return []
    return _assignment_files(root, _git_files(root, "--others", "--exclude-standard") or [])


def _assignment_files(root: Path, names: list[str]) -> list[str]:
    kept = set()
    for name in names:
        if any(fnmatch.fnmatch(name, pattern) for pattern in EXCLUDED):
            continue
        path = root / name
        if path.is_file() and not path.is_symlink():  # a deleted but tracked file is skipped
            kept.add(name)
    return sorted(kept)


def runtime_files(root: Path) -> list[str]:
    """The files student code may import or read: the assignment less its tests and docs."""
    return [
        name for name in project_files(root)
        if not name.startswith("tests/") and name not in AUTOGRADER_FILES
        and not name.endswith((".md", ".gif"))
    ]
