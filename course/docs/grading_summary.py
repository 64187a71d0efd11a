"""HOMEWORK.md's grading table, generated from ``course/points.json`` and the graded tests.

    python -m course.grading_summary           # rewrite the table in HOMEWORK.md
    python -m course.grading_summary --check   # exit 1 if HOMEWORK.md's table is out of date

The table sits between the whole lines ``<!-- BEGIN GENERATED grading -->`` and
``<!-- END GENERATED grading -->``. It gives the points of each part of the code, how many of
them the hidden tests carry, and the limits the grader runs student code under; a tooling test
fails when the table and the points file disagree, so changing points means running this.
"""

from __future__ import annotations

import argparse
import sys
from collections import defaultdict
from pathlib import Path
from typing import Any

from course.docs.generated_docs import write_or_check
from course.docs.listing import DEFAULT_POINTS, load_points
from course.grade.graded_tests import build_suite
from course.sandbox.limits import DEFAULT_MEMORY_MB

REPO = Path(__file__).resolve().parents[2]
HOMEWORK = REPO / "HOMEWORK.md"

# The part of the homework each graded test belongs to, by the first word of its name. A new
# prefix must be named here, so that no test lands in the table without a part.
PARTS = {
    "run_episode": "Problem 1: `run_episode`",
    "final": "Problem 2: `final`",
    "future": "Problem 2: `future`",
    "random": "Problem 2: `random`",
    "no_hindsight": "Problem 2: `no_hindsight` stores the episode unchanged",
    "train": "Problems 1 and 2 together: a short training run learns 6 bits with `final`",
}


def part_of(test_name: str) -> str:
    prefix = test_name.split(".", 1)[0]
    if prefix not in PARTS:
        raise ValueError(f"graded test {test_name!r}: no part of the homework is named for "
                         f"{prefix!r} in course/docs/grading_summary.py")
    return PARTS[prefix]


def grading_table(points: dict[str, dict[str, Any]], time_limits_s: dict[str, float],
                  memory_mb: int) -> str:
    """The Markdown block (without the marker lines) for these points, the time limit of each
    group of tests (by group name) and the memory limit."""
    total: dict[str, float] = defaultdict(float)
    hidden: dict[str, float] = defaultdict(float)
    for name, entry in points.items():
        part = part_of(name)
        total[part] += entry["points"]
        if entry["visibility"] != "visible":
            hidden[part] += entry["points"]
    rows = [f"| {part} | {total[part]:g} | {hidden[part]:g} |"
            for part in PARTS.values() if total.get(part)]
    grand_total = sum(total.values())
    grand_hidden = sum(hidden.values())
    training = {limit for group, limit in time_limits_s.items() if group.startswith("train")}
    others = {limit for group, limit in time_limits_s.items() if not group.startswith("train")}
    limits = " or ".join(f"{limit:g} s" for limit in sorted(others))
    if training:
        limits += " for a group of tests, " + " or ".join(f"{t:g} s" for t in sorted(training))
        limits += " for the training run"
    return "\n".join([
        "| part | points | of which in hidden tests |",
        "|---|---|---|",
        *rows,
        f"| **all** | **{grand_total:g}** | **{grand_hidden:g}** |",
        "",
        f"The grader runs your code with time limits ({limits}) and a memory limit of "
        f"{memory_mb / 1024:g} GB (less where the grading machine has less).",
    ])


def current_table(points_path: Path = DEFAULT_POINTS) -> str:
    points = load_points(points_path)
    groups, _ = build_suite()
    limits = {group.name: group.time_limit_s for group in groups}
    return grading_table(points, limits, DEFAULT_MEMORY_MB)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m course.grading_summary",
                                     description="Write HOMEWORK.md's grading table.")
    parser.add_argument("--check", action="store_true",
                        help="only check that HOMEWORK.md's table is up to date")
    args = parser.parse_args(argv)
    return write_or_check(HOMEWORK, "grading", current_table(), check=args.check,
                          what="grading table", command="python -m course.grading_summary",
                          source="course/points.json")


if __name__ == "__main__":
    sys.exit(main())
