"""The points file, ``course/points.json``: points and visibility of every graded test.

Grading reads it for every submission, so it is grading's (``load_points``); the staff pages that
show it (``course/docs/listing.py``, ``course/docs/grading_summary.py``) import it from here.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from course.grade.graded_tests.base import GradedTest

DEFAULT_POINTS = Path(__file__).resolve().parents[1] / "points.json"
VISIBILITIES = ("visible", "hidden", "after_due_date", "after_published")


def load_points(path: Path = DEFAULT_POINTS,
                tests: Sequence[GradedTest] | None = None) -> dict[str, dict[str, Any]]:
    """Points and visibility per test, checked; with ``tests``, the file must name exactly
    theirs. Raises ``ValueError`` with what is wrong."""
    entries = json.loads(path.read_text(encoding="utf-8"))["tests"]
    if tests is not None:
        names = {test.name for test in tests}
        missing, extra = sorted(names - set(entries)), sorted(set(entries) - names)
        if missing or extra:
            raise ValueError(f"{path}: no points for {missing}; points for unknown tests {extra}")
    for name, entry in entries.items():
        if not isinstance(entry.get("points"), int | float) or entry["points"] < 0:
            raise ValueError(f"{path}: {name}: points must be a number >= 0")
        if entry.get("visibility") not in VISIBILITIES:
            raise ValueError(f"{path}: {name}: visibility must be one of {VISIBILITIES}")
    return entries
