"""Grade one submission, or a folder of them.

    python -m course.grade SUBMISSION [--out results.json]
    python -m course.grade --batch FOLDER [--out dist/grades] [--release AUTOGRADER]
    python -m course.grade --list

SUBMISSION is a zip or a folder holding ``trainer.py`` and ``run_episode.py`` (anywhere inside).
For each group of graded tests, a fresh workspace is made from the reference files with the
student's two files in place of the solved ones (the handout's starter for a missing one), and
the group's probes run in a child process with a time and a memory limit (``sandbox``). The
checks then judge the records here, in the grading process (``graded_tests``), and points come
from ``course/points.json``. ``results.json`` is always written, also when the submission is
broken or the grader itself fails.

With ``--batch``, every subfolder and zip of FOLDER is one student's submission: each gets
``OUT/<name>/results.json``, and ``OUT/scores.csv`` lists them all. FOLDER may be a Gradescope
export (its ``submission_metadata.yml`` names the students); ``OUT/tests.csv`` says which tests
the students failed, ``OUT/students.csv`` has one row per student for an LMS, and ``OUT/diffs/``
holds the files for a similarity check. ``--release`` grades with a released autograder, so every
row carries its version; ``--regrade NAME`` grades only that submission again and updates its
rows, refusing to mix grader versions in one scores.csv (``course/term/batch.py`` grades
the batch, ``course/term/term.py`` says who each submission is and writes what staff read).
"""

from __future__ import annotations

import argparse
import fnmatch
import functools
import importlib
import importlib.util
import os
import shutil
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from course.build.markers import make_starter
from course.build.project_files import runtime_files
from course.build.version import grader_version
from course.grade import messages, report
from course.grade.changes import changes_outside_regions, unified_diff
from course.grade.graded_tests import build_suite
from course.grade.graded_tests.base import CheckFailed, GradedTest, Group, Skipped
from course.grade.points import DEFAULT_POINTS, load_points
from course.grade.submission import STUDENT_FILES, Submission, find_submission
from course.sandbox import isolation, scratch
from course.sandbox.isolation import Isolation, IsolationUnavailable
from course.sandbox.limits import DEFAULT_MEMORY_MB
from course.sandbox.sandbox import ChildRun, run_probes

REPO = Path(__file__).resolve().parents[2]
# The grading process's own address space: the children's records are capped, and so is it, so
# that a flood ends in a grader error with a message rather than in a machine out of memory. In a
# container it is the container's memory plus UNUSED_ADDRESS_SPACE_MB, what torch and the C
# libraries map without ever using: grading the reference, the grading process mapped 1,147 MB
# at its peak and used 404 MB of memory, so the container's memory alone would stop the reference.
GRADER_MEMORY_MB = 8192
UNUSED_ADDRESS_SPACE_MB = 1024
MAX_DIFF_LINES = 400


def select(tests: list[GradedTest], only: Sequence[str] | None) -> list[GradedTest]:
    if not only:
        return tests
    for pattern in only:
        if not any(fnmatch.fnmatchcase(test.name, pattern) for test in tests):
            raise ValueError(f"--only {pattern!r} matches no graded test")
    return [t for t in tests if any(fnmatch.fnmatchcase(t.name, p) for p in only)]


def reference_starters(root: Path) -> dict[str, str]:
    """The handout's version of each student file (the grader's root may hold it already)."""
    return {name: make_starter((root / name).read_bytes().decode("utf-8"), name)
            for name in STUDENT_FILES}


def make_workspace(folder: Path, root: Path, files: dict[str, bytes]) -> None:
    for name in runtime_files(root):
        target = folder / name
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(root / name, target)
    for name, data in files.items():
        (folder / name).write_bytes(data)


def run_group(group: Group, probe_ids: frozenset[str], root: Path, files: dict[str, bytes],
              starters: dict[str, str], time_limit_s: float | None,
              memory_limit_mb: int, isolation_: Isolation, deadline: Deadline) -> ChildRun:
    """One sandboxed child process for the group's probes that the chosen tests read."""
    probes = [probe.request() for probe in group.probes if probe.id in probe_ids]
    limit = deadline.allow(time_limit_s or group.time_limit_s)
    if limit <= 0:
        return ChildRun(not_run=deadline.message())
    # Removed whatever the student's code left in it (course/sandbox/scratch.py).
    with scratch.temporary_folder(prefix=f"grade-{group.name}-") as folder:
        os.chmod(folder, 0o711)  # a sandbox user may reach its workspace, and list nothing
        workspace = Path(folder) / "workspace"
        workspace.mkdir()
        make_workspace(workspace, root, files)
        run = run_probes(workspace, probes, time_limit_s=limit,
                         memory_limit_mb=memory_limit_mb, starters=starters,
                         isolation_=isolation_)
    # The address-space limit is the child's own; a container's memory (768 MB on Gradescope's
    # smallest machine) may be the tighter one, and the messages name the one that applies.
    run.memory_limit_mb = min(memory_limit_mb, isolation.container_memory_mb() or memory_limit_mb)
    return run


@dataclass(frozen=True)
class Child:
    """One child process: the probes of one group that public tests read, or those that only
    hidden tests read. A child never holds both, so nothing a public test shows (an exception's
    message, what the code printed) can carry a hidden test's inputs."""

    group: Group
    public: bool
    probe_ids: frozenset[str]

    @property
    def name(self) -> str:
        return self.group.name if self.public else f"{self.group.name} (hidden tests)"


def split_children(groups: Sequence[Group], tests: Sequence[GradedTest],
                   points: dict[str, dict[str, Any]]) -> list[Child]:
    """The children that run the chosen ``tests``' probes, group by group, public part first."""
    children = []
    for group in groups:
        chosen = [test for test in tests if test.group == group.name]
        public = {p for t in chosen if points[t.name]["visibility"] == report.PUBLIC
                  for p in t.probes}
        hidden = {p for t in chosen for p in t.probes} - public
        children.extend(Child(group, part == public, frozenset(part))
                        for part in (public, hidden) if part)
    return children


@dataclass
class Deadline:
    """The grader's total time budget (Gradescope stops a run after 10 minutes by default).

    A child gets at most what is left of the budget less ``RESERVE_S``, kept for the checks made
    here (the training test trains a network) and for writing results.json; a group that would
    get less than ``MIN_CHILD_S`` is not run, and its tests fail with ``message()``.
    """

    seconds: float | None
    start: float = field(default_factory=time.monotonic)
    RESERVE_S = 60.0
    MIN_CHILD_S = 5.0

    def allow(self, limit_s: float) -> float:
        if self.seconds is None:
            return limit_s
        left = self.seconds - (time.monotonic() - self.start) - self.RESERVE_S
        return min(limit_s, left) if left >= self.MIN_CHILD_S else 0.0

    def message(self) -> str:
        return messages.deadline_message(self.seconds)


# --- turning what came back into verdicts ---------------------------------------------------------

# What the grading process runs to see whether it can build an environment that a probe may
# skip for (``probe.Skip``), from the grader's root: only where this fails is a test skipped.
ENVIRONMENT_CHECKS = {
    "sawyer": "from sawyer_action_discretize import make_sawyer_reach_discrete\n"
              "make_sawyer_reach_discrete().close()",
    "bit_flip": "from bit_flip_env import BitFlipEnv\nBitFlipEnv(num_bits=2)",
}


@functools.cache
def environment_available(name: str | None, root: Path = REPO) -> bool:
    """Whether the grader itself can build the environment ``name``, checked once per grading
    process (asked only when a child skipped a probe). An environment the grader does not know
    counts as available: only the grader's own failure excuses a test."""
    code = ENVIRONMENT_CHECKS.get(name or "")
    if code is None:
        return True
    if name == "sawyer" and importlib.util.find_spec("mujoco") is None:
        return False  # the cheap answer where MuJoCo is not installed at all
    try:
        done = subprocess.run([sys.executable, "-c", code], cwd=root, capture_output=True,
                              env={**os.environ, "PYTHONPATH": str(root)}, timeout=120)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return done.returncode == 0


def skipped_status(record: dict[str, Any], root: Path) -> tuple[str, str]:
    """A child's skip stands only if the grader cannot build the environment either: where the
    grader can, the ImportError came from the submission's code, and the test fails."""
    reason, environment = record.get("reason", ""), record.get("environment")
    if not environment_available(environment, root):
        return "skipped", reason
    return "failed", messages.refused_skip_message(environment, reason)


def evaluate(test: GradedTest, runs: dict[str, ChildRun], root: Path = REPO) -> tuple[str, str]:
    """(status, message) of one test from the records of its probes (``runs``: probe id -> the
    child that ran it)."""
    data = {}
    for probe_id in test.probes:
        run = runs[probe_id]
        record = run.record(probe_id)
        if record is None or run.stopped:  # a child stopped at a limit earns none of its probes
            return "failed", messages.missing_message(probe_id, run)
        if record["event"] == "skipped":
            return skipped_status(record, root)
        if record["event"] == "error":
            return "failed", messages.error_message(record, run)
        data[probe_id] = record["data"]
    try:
        return "passed", test.check(data)
    except CheckFailed as failure:
        return "failed", str(failure)
    except Skipped as skip:
        return "skipped", str(skip)
    except Exception as error:  # a value shaped unlike anything the check expects
        return "failed", messages.unreadable_message(error)


TRUSTED_MODULES = ("numpy", "torch", "gymnasium", "course.grade.graded_tests.base",
                   "course.grade.graded_tests.inputs",
                   "course.grade.graded_tests.owners", "course.grade.graded_tests.relabel",
                   "course.grade.graded_tests.episodes", "course.grade.graded_tests.training",
                   "course.grade.graded_tests.replay", "course.grade.graded_tests.values")
# The assignment's modules the training check runs, from the grader's root.
TRUSTED_ROOT_MODULES = ("bit_flip_env", "replay_buffer", "q_network", "run_records",
                        "command_line", "config")


def import_trusted_modules(root: Path) -> None:
    """Import every module the checks use before the first child starts, so nothing a child
    might leave on disk is imported later; a module that fails shows again in its check."""
    if str(root) not in sys.path:
        sys.path.insert(0, str(root))
    for module in (*TRUSTED_MODULES, *TRUSTED_ROOT_MODULES):
        try:
            importlib.import_module(module)
        except Exception:
            pass


def _diff(starter: str, submitted: bytes, name: str) -> str:
    lines = unified_diff(starter, submitted, name).splitlines(keepends=True)
    if len(lines) > MAX_DIFF_LINES:
        lines = lines[:MAX_DIFF_LINES] + [f"... ({len(lines) - MAX_DIFF_LINES} more lines)\n"]
    return "".join(lines)


def grade_submission(
    path: Path,
    *,
    points_path: Path = DEFAULT_POINTS,
    only: Sequence[str] | None = None,
    time_limit_s: float | None = None,
    memory_limit_mb: int = DEFAULT_MEMORY_MB,
    jobs: int | None = None,
    root: Path = REPO,
    isolation_: Isolation | str = "auto",
    deadline_s: float | None = None,
    protected: Sequence[Path] = (),
) -> report.Grading:
    """Grade the submission at ``path``; problems with the submission become failed tests.

    Student code runs under ``isolation_`` (a mode of ``course.sandbox.isolation``, or ``auto``
    for the strongest this machine offers; ``IsolationUnavailable`` if there is none).
    ``deadline_s`` bounds the whole grading, ``protected`` names more paths a sandbox user must
    not read (the results' folder) besides the grader's root and the submission.
    """
    start = time.monotonic()
    deadline = Deadline(deadline_s, start)
    if isinstance(isolation_, str):
        isolation_ = isolation.choose(isolation_)
    isolation.check_reachable(isolation_)
    isolation.check_protected(isolation_, [root, Path(path), *protected])
    import_trusted_modules(root)
    groups, tests = build_suite()
    points = load_points(points_path, tests)
    tests = select(tests, only)
    starters = reference_starters(root)
    submission: Submission = find_submission(path)
    grading = report.Grading(version=grader_version(root))
    if not isolation_.isolated:
        grading.notes.append(messages.unisolated_note(isolation_.describe()))
    grading.problem = submission.problem
    if submission.problem:
        grading.notes.append(submission.problem)
    else:
        grading.notes.extend(submission.notes)
    files = {name: submission.files.get(name, starters[name].encode("utf-8"))
             for name in STUDENT_FILES}
    for name, data in submission.files.items():
        grading.diffs[name] = _diff(starters[name], data, name)
        grading.changes[name] = changes_outside_regions(
            starters[name], data.decode("utf-8", errors="replace"))
    if submission.problem:  # no grade: nothing runs, and every test fails with the one line
        for test in tests:
            entry = points[test.name]
            grading.tests.append(report.TestResult(test.name, test.description, 0.0,
                                                   float(entry["points"]), entry["visibility"],
                                                   "failed", submission.problem))
        grading.seconds = time.monotonic() - start
        return grading

    children = split_children(groups, tests, points)
    workers = jobs or min(4, os.cpu_count() or 1)
    if isolation_.mode == "user":
        # Without namespaces two children at once could talk (an abstract socket, a file in
        # /tmp): one at a time, each swept before the next starts, leaves them no channel.
        workers = 1
    with ThreadPoolExecutor(max_workers=workers) as pool:
        # The longest group first, so it does not start last and keep the others waiting.
        futures = [(child, pool.submit(run_group, child.group, child.probe_ids, root, files,
                                       starters, time_limit_s, memory_limit_mb, isolation_,
                                       deadline))
                   for child in sorted(children, key=lambda c: -c.group.time_limit_s)]
        ran = [(child, future.result()) for child, future in futures]
    runs = {probe_id: run for child, run in ran for probe_id in child.probe_ids}

    readers = Counter(probe_id for test in tests for probe_id in test.probes)
    for test in tests:
        status, message = evaluate(test, runs, root)
        for probe_id in test.probes:  # judged by every test that reads it: let its record go
            readers[probe_id] -= 1
            if not readers[probe_id]:
                runs[probe_id].release(probe_id)
        entry = points[test.name]
        max_score = 0.0 if status == "skipped" else float(entry["points"])
        score = max_score if status == "passed" else 0.0
        grading.tests.append(report.TestResult(test.name, test.description, score, max_score,
                                               entry["visibility"], status, message))
    for child, run in sorted(ran, key=lambda pair: children.index(pair[0])):
        if run.output_bytes:
            text = messages.printed_message(run.output, run.output_bytes, child.name)
            # What was printed during a hidden test may tell its inputs or results.
            (grading.code_output if child.public else grading.hidden_code_output).append(text)
    grading.seconds = time.monotonic() - start
    return grading


# --- command line ---------------------------------------------------------------------------------

def grade_to_file(path: Path, out: Path, **options: Any) -> report.Grading | None:
    """Grade and write results.json, whatever happens; returns None on a grader failure."""
    start = time.monotonic()
    try:
        grading = grade_submission(path, **options)
    except Exception as error:  # the grader's own failure: still leave a visible results.json
        version = grader_version(options.get("root", REPO))
        report.write_json(report.internal_error_json(error, time.monotonic() - start, version),
                          out)
        print(f"{path}: grader error: {type(error).__name__}: {error}", file=sys.stderr)
        return None
    report.write_json(report.results_json(grading), out)
    return grading


def limit_own_memory(megabytes: int) -> None:
    """Cap this process's address space at ``megabytes``, or, in a container with less memory, at
    that memory plus ``UNUSED_ADDRESS_SPACE_MB`` (where the OS allows it and it is not lower
    already). Only the soft limit follows the container: the hard one stays at ``megabytes``, so
    a child can still take the address-space limit it is given (``--memory-limit-mb``)."""
    try:
        import resource
    except ImportError:
        return
    ceiling = megabytes * 1024 * 1024
    container = isolation.container_memory_mb()
    fits = container + UNUSED_ADDRESS_SPACE_MB if container else megabytes
    limit = min(megabytes, fits) * 1024 * 1024
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    if soft == resource.RLIM_INFINITY or soft > limit:
        hard = ceiling if hard == resource.RLIM_INFINITY or hard > ceiling else hard
        resource.setrlimit(resource.RLIMIT_AS, (min(limit, hard), hard))


def print_list(points_path: Path) -> int:
    """``--list``: the table of the graded tests (see ``course.docs.listing``)."""
    # Imported here: the table is a staff page's, and grading a submission needs none of it.
    from course.docs import listing
    _, tests = build_suite()
    try:
        points = load_points(points_path, tests)
    except (OSError, ValueError) as problem:
        print(f"error: {problem}", file=sys.stderr)
        return 1
    print(listing.plain(listing.rows(tests, points)))
    print()
    print(listing.totals_line(tests, points))
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m course.grade", description=__doc__.split(
        "\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("submission", type=Path, nargs="?", help="a zip or folder (with --batch: "
                        "a folder of them, one per student)")
    parser.add_argument("--list", action="store_true",
                        help="grade nothing: print every graded test with its points, "
                             "visibility, public twins and description")
    parser.add_argument("--batch", action="store_true", help="grade every subfolder and zip")
    parser.add_argument("--changed-only", action="store_true",
                        help="with --batch: grade nothing, list the students whose files change "
                             "given code outside the TODO regions (and write OUT/changed.csv)")
    parser.add_argument("--out", type=Path, default=None,
                        help="results.json to write (default ./results.json); with --batch, the "
                             "folder for the results (default dist/grades)")
    parser.add_argument("--points", type=Path, default=DEFAULT_POINTS,
                        help="the points file: points and visibility per test")
    parser.add_argument("--only", action="append", metavar="PATTERN",
                        help="grade only the tests matching this glob, e.g. 'final.*' (repeatable)")
    parser.add_argument("--time-limit", type=float, default=None, metavar="SECONDS",
                        help="wall-time limit of each child process (default: per group)")
    parser.add_argument("--memory-limit-mb", type=int, default=DEFAULT_MEMORY_MB,
                        help="address-space limit of each child process")
    parser.add_argument("--isolation", default="auto", choices=("auto", *isolation.MODES),
                        help="how student code is isolated (default: the strongest this machine "
                             "offers; see course/README.md); 'none' grades unisolated, with a "
                             "warning in every report")
    parser.add_argument("--protect", action="append", type=Path, default=[], metavar="PATH",
                        help="with --isolation user: refuse to grade unless the sandbox user "
                             "cannot read PATH either (repeatable; run_autograder names every "
                             "file of the autograder's root but the venv)")
    parser.add_argument("--deadline", type=float, default=None, metavar="SECONDS",
                        help="total time for grading one submission; tests whose turn comes "
                             "after it fail as not run (run_autograder sets it)")
    parser.add_argument("--jobs", type=int, default=None,
                        help="child processes run at once (default: CPU count, at most 4)")
    parser.add_argument("--regrade", action="append", metavar="NAME",
                        help="with --batch: grade only this submission (a student, submission "
                             "folder or email; repeatable) and update its rows in OUT/scores.csv "
                             "and OUT/tests.csv")
    parser.add_argument("--allow-mixed-versions", action="store_true",
                        help="with --regrade: write a scores.csv whose rows carry more than one "
                             "grader version (refused without it), and say which rows differ")
    parser.add_argument("--release", type=Path, metavar="AUTOGRADER",
                        help="with --batch: grade with this released autograder (its zip from "
                             "python -m course.release, or the zip unpacked) instead of this "
                             "checkout, so every row carries the release's version")
    args = parser.parse_args(argv)
    limit_own_memory(GRADER_MEMORY_MB)
    if args.list:
        return print_list(args.points)
    if args.submission is None:
        parser.error("give a submission (or --list)")
    try:
        chosen = isolation.choose(args.isolation)
        isolation.check_reachable(chosen)
    except IsolationUnavailable as problem:
        print(f"python -m course.grade: error: {problem}", file=sys.stderr)
        return 2
    if not chosen.isolated:
        print(f"WARNING: {chosen.describe()}", file=sys.stderr)
    options = {"points_path": args.points, "only": args.only, "time_limit_s": args.time_limit,
               "memory_limit_mb": args.memory_limit_mb, "jobs": args.jobs,
               "isolation_": chosen, "deadline_s": args.deadline,
               "protected": [path.resolve() for path in args.protect]}
    if args.batch:
        # Imported here, not at the top: grading one submission (Gradescope's run) needs none of
        # a term's tools, and so loads none of them (course/tests/test_layout.py checks it).
        from course.term import batch, term
        if not args.submission.is_dir():
            parser.error(f"--batch needs a folder, got {args.submission}")
        out = args.out or REPO / "dist" / "grades"
        if args.release:
            if args.points != DEFAULT_POINTS or args.changed_only:
                parser.error("--release grades with the release's own points file, and "
                             "--changed-only grades nothing: leave --points and "
                             "--changed-only out")
            return batch.batch_with_release(args, out)
        try:
            if args.changed_only:
                changed = batch.list_changed(args.submission, out)
                print(f"{len(changed)} students changed given code; wrote {out / term.CHANGED_CSV}")
                return 0
            rows = batch.grade_batch(args.submission, out, args.regrade,
                                     args.allow_mixed_versions, **options)
        except term.TermError as problem:  # a broken export: one line, no traceback
            print(f"python -m course.grade: error: {problem}", file=sys.stderr)
            return 1
        print(f"graded {len(rows)} submissions; wrote {out / term.SCORES_CSV}, "
              f"{out / term.STUDENTS_CSV} and {out / term.TESTS_CSV}")
        return 0
    if args.changed_only or args.regrade or args.release or args.allow_mixed_versions:
        parser.error("--changed-only, --regrade, --release and --allow-mixed-versions go with "
                     "--batch")
    out = args.out or Path("results.json")
    options["protected"].append(out.resolve())
    grading = grade_to_file(args.submission, out, **options)
    if grading is not None:
        print(report.table(grading))
        print()
        print(report.summary(grading))
        for note in grading.notes:
            print(f"note: {note}")
    print(f"wrote {out}")
    return 0 if grading is not None else 1


if __name__ == "__main__":
    sys.exit(main())
