"""Build the Gradescope autograder zip.

    python -m course.make_autograder [--out dist/autograder.zip]

Gradescope unpacks the zip into /autograder/source, runs ``setup.sh`` once to build the image and
``run_autograder`` for every submission. The zip holds those two scripts at its root, the grader
(of ``course/`` only the modules grading runs, the hidden tests among them, and the points file;
the staff's scripts, pages and tests stay out) and the assignment's files the student code
imports. ``trainer.py`` and ``run_episode.py`` go in as the handout's starters, not as the
solution: the grader needs them only for the diff and for a missing file, so the solution never
sits on the machine that runs the students' code.
"""

from __future__ import annotations

import argparse
import ast
import sys
from pathlib import Path

from course.build.make_handout import write_zip
from course.build.markers import make_starter
from course.build.project_files import runtime_files, untracked_files
from course.grade.submission import STUDENT_FILES

REPO = Path(__file__).resolve().parents[2]
COURSE = Path(__file__).resolve().parents[1]
SCRIPTS = ("setup.sh", "run_autograder")
# What grading runs: run_autograder and setup.sh run ``python -m course.grade``, and the grader
# starts two files by path, not by import: the process every child is forked from
# (isolation.py's LAUNCHER) and the probe it copies into the child's view (sandbox.py's
# PROBE_SCRIPT).
GRADING_ENTRY_POINTS = ("course.grade.__main__", "course.sandbox.launcher", "course.grade.probe")
# The data grading reads from course/ (course/grade/points.py's DEFAULT_POINTS).
GRADING_DATA = ("course/points.json",)


def _module_path(module: str, root: Path) -> Path | None:
    """The file of a module of ``root``'s packages (``course.x`` -> course/x.py), or None."""
    base = root.joinpath(*module.split("."))
    for path in (base.with_suffix(".py"), base / "__init__.py"):
        if path.is_file():
            return path
    return None


def _imported_modules(path: Path, module: str) -> set[str]:
    """Every module name ``path`` (the module ``module``) imports, at any depth of its code
    (imports inside functions count: they run when grading calls them)."""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parent = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                base = f"{parent}.{base}" if base else parent
            found.add(base)
            # ``from course.grade import report`` imports the module course.grade.report.
            found.update(f"{base}.{alias.name}" for alias in node.names)
    return found


def grading_modules(root: Path = REPO) -> list[str]:
    """Relative paths of the Python files grading runs: the entry points, every module of
    ``course`` they import at any depth, and the packages (``__init__.py``) that hold them."""
    seen: dict[str, Path] = {}
    pending = list(GRADING_ENTRY_POINTS)
    while pending:
        module = pending.pop()
        path = _module_path(module, root)
        if module in seen or path is None or module.split(".")[0] != "course":
            continue
        seen[module] = path
        parts = module.split(".")
        pending.extend(".".join(parts[:end]) for end in range(1, len(parts)))
        pending.extend(_imported_modules(path, module))
    return sorted(path.relative_to(root).as_posix() for path in seen.values())


def autograder_files(root: Path = REPO) -> dict[str, tuple[bytes, int]]:
    """Relative path -> (content, file mode) of everything in the autograder zip."""
    files: dict[str, tuple[bytes, int]] = {}
    for name in runtime_files(root):
        data = (root / name).read_bytes()
        if name in STUDENT_FILES:
            data = make_starter(data.decode("utf-8"), name).encode("utf-8")
        files[name] = (data, 0o644)
    # Only what grading runs: staff pages (the rubric's answers), the tooling's tests and the
    # staff's scripts stay off the machine that runs the students' code.
    for name in (*grading_modules(), *GRADING_DATA):
        files[name] = ((REPO / name).read_bytes(), 0o644)
    for script in SCRIPTS:
        files[script] = ((COURSE / "build" / "autograder" / script).read_bytes(), 0o755)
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
