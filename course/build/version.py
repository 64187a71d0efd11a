"""Which grader graded: the release's ``version.json``, or a label for a plain checkout.

``python -m course.release`` writes ``version.json`` at the autograder zip's root; the grader reads
it from its own root and copies it into every results.json (``extra_data``) and scores.csv, so a
result can always be traced to the release that produced it. A checkout that was never released
has no such file: its version is ``unreleased-<short commit>``, or ``unreleased-unknown`` where git
or the repository is missing (the unpacked autograder has no ``.git``).
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path
from typing import Any

VERSION_FILE = "version.json"  # at the autograder's root, written by course.build.release


def _short_commit(root: Path) -> str | None:
    # Only the root's own repository: an autograder unpacked inside some other checkout must not
    # borrow that checkout's commit.
    if not (root / ".git").exists():
        return None
    try:
        found = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root,
                               capture_output=True, text=True, check=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return None
    return found.stdout.strip() or None


def grader_version(root: Path) -> dict[str, Any]:
    """The grader's version: the content of ``root/version.json`` when there is one (its
    ``version`` key is the label), else ``{"version": "unreleased-<commit or unknown>"}``."""
    path = root / VERSION_FILE
    if path.is_file():
        try:
            stamp = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
            # A broken stamp must not stop grading; the label says what happened instead.
            return {"version": f"unreadable-{VERSION_FILE}", "problem": str(error)}
        if isinstance(stamp, dict) and isinstance(stamp.get("version"), str):
            return stamp
        return {"version": f"unreadable-{VERSION_FILE}", "problem": "no 'version' string in it"}
    return {"version": f"unreleased-{_short_commit(root) or 'unknown'}"}
