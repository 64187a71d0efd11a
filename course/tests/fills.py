"""Submissions for the staff tests, made as a student makes them: whole TODO regions filled.

A test writes the code of the regions it is about (a student's fill, in its own words) and every
other region keeps the reference's code, read from the markers (``markers.fill_regions``). No
test holds a copy of the reference's text, so tidying the solution breaks none of them.
"""

from collections.abc import Mapping
from pathlib import Path

from course.docs import one_slip
from course.grade import grade, report
from course.grade.graded_tests import build_suite

REPO = Path(__file__).resolve().parents[2]
# The regions, by their TODO line.
FINAL, FUTURE, RANDOM, STEP = one_slip.FINAL, one_slip.FUTURE, one_slip.RANDOM, one_slip.STEP


def submission(fills: Mapping[str, str] | None = None, *,
               appended: Mapping[str, str] | None = None) -> dict[str, str]:
    """The two student files: ``fills`` (TODO -> code) in their regions, the reference's code in
    the others, and ``appended`` (file -> text) added at the end of a file (module-level code)."""
    files = one_slip.submission(fills or {}, REPO)
    return {name: text + (appended or {}).get(name, "") for name, text in files.items()}


def write(folder: Path, files: Mapping[str, str]) -> Path:
    """A submission folder holding ``files``."""
    folder.mkdir(parents=True)
    for name, text in files.items():
        (folder / name).write_text(text, encoding="utf-8")
    return folder


def grade_slip_in_group(folder: Path, fill_name: str, test: str) -> report.Grading:
    """The one-slip fill ``fill_name`` (of course/docs/one_slip.py) written to ``folder`` and
    graded on every test of the group that holds ``test`` only (one child per part, no
    training unless ``test`` is the training test's)."""
    groups = {graded.name: graded.group for graded in build_suite()[1]}
    fill = one_slip.FILLS[fill_name]
    written = write(folder, submission({fill.todo: fill.code}))
    in_group = [name for name, group in groups.items() if group == groups[test]]
    return grade.grade_submission(written, only=in_group, jobs=1)
