"""Submissions for the staff tests, made as a student makes them: whole TODO regions filled.

A test writes the code of the regions it is about (a student's fill, in its own words) and every
other region keeps the reference's code, read from the markers (``markers.fill_regions``). No
test holds a copy of the reference's text, so tidying the solution breaks none of them.
"""

from collections.abc import Mapping
from pathlib import Path

from course.docs import one_slip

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
