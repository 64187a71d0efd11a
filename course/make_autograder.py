"""Build the Gradescope autograder zip.

    python -m course.make_autograder [--out dist/autograder.zip]

Gradescope unpacks the zip into /autograder/source, runs ``setup.sh`` once to build the image and
``run_autograder`` for every submission. The zip holds those two scripts at its root, the grader
(``course/``: the graded tests, hidden ones included, and the points file) and the assignment's
files the student code imports. ``trainer.py`` and ``run_episode.py`` go in as the handout's
starters, not as the solution: the grader needs them only for the diff and for a missing file,
so the solution never sits on the machine that runs the students' code.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from course.make_handout import write_zip
from course.markers import make_starter
from course.project_files import runtime_files, untracked_files
from course.submission import STUDENT_FILES

REPO = Path(__file__).resolve().parent.parent
COURSE = Path(__file__).resolve().parent
SCRIPTS = ("setup.sh", "run_autograder")


def autograder_files(root: Path = REPO) -> dict[str, tuple[bytes, int]]:
    """Relative path -> (content, file mode) of everything in the autograder zip."""
    files: dict[str, tuple[bytes, int]] = {}
    for name in runtime_files(root):
        data = (root / name).read_bytes()
        if name in STUDENT_FILES:
            data = make_starter(data.decode("utf-8"), name).encode("utf-8")
        files[name] = (data, 0o644)
    for path in sorted(COURSE.rglob("*")):
        relative = path.relative_to(COURSE)
        # Staff pages stay out: student code runs in the grader's container and could read
        # the rubric's answers to the written questions.
        # The tooling's tests are staff material too, and grading never runs them.
        if path.is_file() and "__pycache__" not in relative.parts and path.suffix != ".pyc" \
                and relative.parts[0] not in ("autograder", "tests") and path.suffix != ".md":
            files[f"course/{relative.as_posix()}"] = (path.read_bytes(), 0o644)
    for script in SCRIPTS:
        files[script] = ((COURSE / "autograder" / script).read_bytes(), 0o755)
    return files


def build(out: Path, root: Path = REPO,
          extra: dict[str, tuple[bytes, int]] | None = None) -> Path:
    """Write the autograder zip to ``out``, with the ``extra`` files (name -> (content, mode))
    added at its root; returns ``out``."""
    files = autograder_files(root)
    files.update(extra or {})
    out.parent.mkdir(parents=True, exist_ok=True)
    scratch = out.with_name(f".{out.name}.partial")
    write_zip(files, scratch, prefix="")
    scratch.replace(out)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m course.make_autograder",
                                     description="Build the Gradescope autograder zip.")
    parser.add_argument("--out", type=Path, default=REPO / "dist" / "autograder.zip",
                        help="the zip to write")
    args = parser.parse_args(argv)
    path = build(args.out)
    for name in untracked_files(REPO):
        print(f"warning: {name} is not tracked by git, so it is not in the autograder",
              file=sys.stderr)
    print(f"wrote {path}: upload it as the assignment's autograder on Gradescope "
          "(setup.sh installs requirements.txt; no network is needed after that)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
