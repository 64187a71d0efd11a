"""The tables made by grading (course/README.md's one-slip and nonsense tables), and the digest of
the inputs each was graded on.

Grading a table's submissions takes minutes, so the test suite does not regrade them on every run.
Instead each table's block ends with a line that names the SHA-256 of every input its grading reads:
the grader's files as the autograder zip holds them (the grading modules under ``course/``, the
points file), the given modules that the student files and the grader import (their import closure,
with ``assets/`` and ``requirements.txt``), the reference's ``trainer.py`` and ``run_episode.py``,
and the modules that define the table's submissions. Files the grading never reads
(``experiments.py``, ``expected_results.json``, the pages) are left out, so a TA's change of a band
or a page needs no regrading. A change to any input makes the digest differ (of a Python file, its
syntax tree: a new comment or hint does not), and then the fast test of the table and
``course.release`` both refuse until the table's command grades its submissions again and writes the
table with the new digest:

    python -m course.one_slip --write      # grade every row, write table and digest (minutes)
    python -m course.one_slip --check      # grade every row, exit 1 unless the README agrees
    python -m course.one_slip --digest     # the digest of the current inputs (instant)
"""

from __future__ import annotations

import argparse
import ast
import hashlib
import multiprocessing
import re
import sys
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from course.build.make_autograder import autograder_files
from course.docs.generated_docs import read_block, replace_block
from course.grade import grade, report
from course.grade.submission import STUDENT_FILES

REPO = Path(__file__).resolve().parents[2]
README = REPO / "course" / "README.md"
# Every child's time limit here: far above any group's own, so that a busy machine cannot make a
# test time out and change a table. No row loops forever.
TIME_LIMIT_S = 600.0
DIGEST_LINE = "<!-- graded on inputs sha256:{digest}; {command} --write grades them again -->"
_DIGEST = re.compile(r"^<!-- graded on inputs sha256:([0-9a-f]{64});")


@dataclass(frozen=True)
class GradedTable:
    """One generated block of course/README.md that grading fills."""

    block: str  # the block's name, between <!-- BEGIN GENERATED name --> and its END line
    command: str  # the command that grades it, e.g. "python -m course.one_slip"
    modules: tuple[str, ...]  # the files that define its submissions (from the repository root)
    submissions: Callable[[], dict[str, dict[str, str]]]  # row -> student file -> text
    table: Callable[[Mapping[str, report.Grading]], str]  # the gradings' Markdown
    # Why a grading cannot be written (e.g. a row earns more than a TA gives), or None.
    refusal: Callable[[Mapping[str, report.Grading]], str | None] = lambda gradings: None


def _imported(source: bytes, filename: str) -> list[str]:
    """The top-level names of every module ``source`` imports, at any depth of its code."""
    names = []
    for node in ast.walk(ast.parse(source, filename)):
        if isinstance(node, ast.Import):
            names.extend(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
            names.append(node.module.split(".")[0])
    return names


def given_modules(shipped: Mapping[str, bytes], root: Path = REPO) -> list[str]:
    """The repository's top-level modules that the student files and the grader's files in
    ``shipped`` (relative path -> content) import, at any depth (imports inside functions
    count, so the probe's environments are found), as relative paths."""
    pending = [Path(name).stem for name in STUDENT_FILES]
    for name, data in shipped.items():
        if name.startswith("course/") and name.endswith(".py"):
            pending.extend(_imported(data, name))
    found: set[str] = set()
    while pending:
        module = pending.pop()
        path = root / f"{module}.py"
        if module in found or not path.is_file():
            continue
        found.add(module)
        pending.extend(_imported(path.read_bytes(), str(path)))
    return sorted(f"{module}.py" for module in found)


def inputs_digest(table: GradedTable, root: Path = REPO) -> str:
    """SHA-256 of everything grading ``table``'s submissions reads (see the module docstring)."""
    shipped = {name: data for name, (data, _) in autograder_files(root).items()}
    files = {name: data for name, data in shipped.items()
             if name.startswith(("course/", "assets/")) or name == "requirements.txt"}
    files.update({name: shipped[name] for name in given_modules(shipped, root)
                  if name in shipped})
    files.update({f"reference/{name}": (root / name).read_bytes() for name in STUDENT_FILES})
    files.update({f"rows/{name}": (root / name).read_bytes() for name in table.modules})
    hasher = hashlib.sha256()
    for name in sorted(files):
        data = files[name]
        if name.endswith(".py"):  # its syntax tree: a comment (a hint) or a blank line changes
            data = ast.dump(ast.parse(data, name)).encode()  # no verdict, so it needs no regrade
        hasher.update(f"{name}\0{len(data)}\0".encode())
        hasher.update(data)
    return hasher.hexdigest()


def with_digest(table: GradedTable, markdown: str, digest: str) -> str:
    """The block's text: the table, then the line naming the digest of its inputs."""
    return f"{markdown}\n\n{DIGEST_LINE.format(digest=digest, command=table.command)}"


def readme_block(table: GradedTable, text: str) -> str:
    """The block of course/README.md's ``text``; ``ValueError`` without its markers."""
    return read_block(text, table.block)


def stored_digest(block: str) -> str | None:
    """The digest named by a block's last line, or None if it names none."""
    found = _DIGEST.match(block.rsplit("\n", 1)[-1])
    return found.group(1) if found else None


def without_digest(block: str) -> str:
    """A block's table, without its digest line."""
    return block.rsplit("\n\n", 1)[0] if stored_digest(block) else block


def staleness(table: GradedTable, root: Path = REPO) -> str | None:
    """Why course/README.md's block of ``table`` was not graded on the current inputs, or None."""
    try:
        block = readme_block(table, (root / "course" / "README.md").read_text(encoding="utf-8"))
    except FileNotFoundError:
        return f"course/README.md, which holds the {table.block} table, is missing"
    except ValueError as problem:
        return f"course/README.md {problem}"
    stored = stored_digest(block)
    if stored is None:
        return (f"course/README.md's {table.block} table names no digest of its inputs "
                f"(run {table.command} --write)")
    if stored != inputs_digest(table, root):
        return (f"course/README.md's {table.block} table was graded on other inputs than these "
                f"(the grader, the reference or the rows changed since): run {table.command} "
                "--write, which grades them again")
    return None


def grade_all(submissions: Mapping[str, Mapping[str, str]], folder: Path,
              jobs: int = 2) -> dict[str, report.Grading]:
    """Grade every submission on every test, ``jobs`` at a time, from the files in ``folder``."""
    for name, files in submissions.items():
        (folder / name).mkdir(parents=True)
        for file, text in files.items():
            (folder / name / file).write_text(text, encoding="utf-8")

    # Each submission in a fresh process, as --batch grades: nothing of one grading (imports,
    # sys.path, signal handlers) reaches another.
    with ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context("spawn")) as pool:
        gradings = pool.map(_grade_one, [folder / name for name in submissions])
        return dict(zip(submissions, gradings, strict=True))


def _grade_one(folder: Path) -> report.Grading:
    start = time.monotonic()
    grading = grade.grade_submission(folder, jobs=1, time_limit_s=TIME_LIMIT_S)
    print(f"{folder.name}: {grading.score:g} / {grading.max_score:g} "
          f"({time.monotonic() - start:.0f} s)", file=sys.stderr, flush=True)
    return grading


def main(table: GradedTable, description: str, argv: Sequence[str] | None = None) -> int:
    """The command of ``table``: grade its rows and print, write or check the block."""
    parser = argparse.ArgumentParser(prog=table.command, description=description)
    action = parser.add_mutually_exclusive_group()
    action.add_argument("--write", action="store_true",
                        help="write the table and its inputs' digest into course/README.md")
    action.add_argument("--check", action="store_true",
                        help="exit 1 unless course/README.md's table is what grading gives now")
    action.add_argument("--digest", action="store_true",
                        help="grade nothing: print the digest of the current inputs, and exit 1 "
                             "if the README's table names another")
    parser.add_argument("--jobs", type=int, default=2, help="submissions graded at once")
    args = parser.parse_args(argv)
    if args.jobs < 1:
        parser.error("--jobs must be at least 1")
    name = table.command.rsplit(".", 1)[-1]
    try:
        block = readme_block(table, README.read_text(encoding="utf-8"))
    except ValueError as problem:
        print(f"{name}: error: course/README.md {problem}", file=sys.stderr)
        return 1
    digest = inputs_digest(table)
    if args.digest:
        print(digest)
        stale = staleness(table)
        if stale:
            print(f"{name}: {stale}", file=sys.stderr)
        return 1 if stale else 0
    start = time.monotonic()
    with tempfile.TemporaryDirectory(prefix=f"{name}-") as folder:
        gradings = grade_all(table.submissions(), Path(folder), args.jobs)
    markdown = table.table(gradings)
    print(markdown)
    print(f"graded {len(gradings)} submissions in {time.monotonic() - start:.0f} s",
          file=sys.stderr)
    refusal = table.refusal(gradings)
    if refusal:
        print(f"{name}: error: {refusal}", file=sys.stderr)
        return 1
    if args.check:
        if without_digest(block) != markdown:
            print(f"{name}: course/README.md's table differs from what grading gives now "
                  f"(run {table.command} --write)", file=sys.stderr)
            return 1
        print(f"{name}: course/README.md's table is what grading gives now", file=sys.stderr)
        return 0
    if args.write:
        README.write_text(replace_block(README.read_text(encoding="utf-8"), table.block,
                                        with_digest(table, markdown, digest)), encoding="utf-8")
        print(f"wrote the table and its inputs' digest into {README}", file=sys.stderr)
    return 0
