"""The batch of a term: grade every submission of a folder, each in a grading process of its own.

    python -m course.grade --batch FOLDER [--out dist/grades] [--release AUTOGRADER]
    python -m course.grade --batch FOLDER --changed-only
    python -m course.grade --batch FOLDER --regrade NAME [--allow-mixed-versions]

``course/grade/grade.py`` keeps the command line and grades one submission; this module runs it
once per student (``grade_batch``), lists who changed given code (``list_changed``) and hands a
batch to a released autograder (``batch_with_release``). What the batch leaves in OUT, who each
submission is and the versions across regrades are ``course/term/term.py``'s. Grading one
submission imports nothing of this module: ``grade.main`` imports it in its ``--batch`` branch.
"""

from __future__ import annotations

import argparse
import multiprocessing
import sys
import tempfile
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any

from course.build.version import grader_version
from course.grade import report
from course.grade.changes import Change, changes_outside_regions, given_code_changes
from course.grade.grade import REPO, grade_to_file, reference_starters
from course.grade.submission import find_submission
from course.sandbox import isolation, scratch
from course.term import term


def students_in(folder: Path) -> list[tuple[str, Path]]:
    """(student name, submission) for every subfolder and zip of ``folder``; a Gradescope
    export's ``submission_metadata.yml`` names them (``course/term/term.py``)."""
    return [(entry.student, entry.path) for entry in term.entries_in(folder)]


def changed_given_code(changes: dict[str, list[Change] | None]) -> str:
    """One line for scores.csv: what the submission changed of the given code, file by file."""
    parts = []
    for name, found in changes.items():
        if found is None:
            parts.append(f"{name}: not valid Python")
        elif given_code_changes(found):
            parts.append(f"{name}: " + ", ".join(str(c) for c in given_code_changes(found)))
    return "; ".join(parts)


def list_changed(folder: Path, out: Path, root: Path = REPO) -> list[dict[str, str]]:
    """``--changed-only``: without grading, the students whose files change given code."""
    starters = reference_starters(root)
    rows = []
    for student, entry in students_in(folder):
        submission = find_submission(entry)
        changes = {name: changes_outside_regions(starters[name],
                                                 data.decode("utf-8", errors="replace"))
                   for name, data in submission.files.items()}
        line = changed_given_code(changes)
        if line:
            rows.append({"student": student, "changed_given_code": line})
            print(f"{student}: {line}", flush=True)
    report.write_changed_csv(rows, out / term.CHANGED_CSV)
    return rows


def _use_temporary_folder(folder: str) -> None:
    """In a batch's grading process: make every temporary folder inside ``folder``, which the
    batch removes even if this process is killed."""
    tempfile.tempdir = folder


def grade_entry(entry: term.Entry, out: Path, starters: dict[str, str], current: str,
                protected: list[Path], worker: Callable[..., report.Grading | None],
                options: dict[str, Any]) -> dict[str, Any]:
    """One submission of a batch: graded by a grading process of its own, started fresh, so
    nothing one submission did reaches the next; its diffs written; its row of scores.csv.
    Whatever fails (the submission cannot be read, the grading process is killed, say for
    memory) becomes the row's ``problem``, with a results.json that says so."""
    results = out / entry.student / "results.json"
    problems = []
    grading = None
    with scratch.temporary_folder(prefix="batch-") as temporary:
        try:
            with ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context(
                    "spawn"), initializer=_use_temporary_folder,
                    initargs=(str(temporary),)) as pool:
                grading = pool.submit(worker, entry.path, results, protected=protected,
                                      **options).result()
            if grading is None:
                problems.append("grader error, see its results.json")
        except BrokenProcessPool:  # killed: by the kernel for memory, or by a person
            problems.append("the grading process was killed before it finished (out of memory? "
                            "the machine's log says); regrade this student alone, with more "
                            "memory")
            isolation.sweep_free_slots()  # what its sandboxes still ran
        except Exception as error:  # the batch goes on, whatever happened
            problems.append(f"grader error: {type(error).__name__}: {error}")
    if grading is None:
        try:
            version = grader_version(options.get("root", REPO))
            report.write_json(report.internal_error_json(RuntimeError(problems[-1]), 0.0,
                                                         version), results)
        except Exception as error:
            problems.append(f"its results.json could not be written: {error}")
    try:
        term.write_diffs(out / term.DIFFS / entry.student, find_submission(entry.path).files,
                         starters)
    except Exception as error:  # e.g. a zip that breaks when read again
        problems.append(f"its diffs could not be written: {type(error).__name__}: {error}")
    if grading is None:
        return {**entry.identity(), "score": 0, "version": current,
                "problem": "; ".join(problems)}
    public, hidden = grading.counts(public=True), grading.counts(public=False)
    return {**entry.identity(), "score": grading.score, "max_score": grading.max_score,
            "public_passed": public[0], "public_total": public[1],
            "hidden_passed": hidden[0], "hidden_total": hidden[1],
            "changed_given_code": changed_given_code(grading.changes),
            "problem": "; ".join([*([grading.problem] if grading.problem else []),
                                  *(n for n in grading.notes
                                    if "not found" in n or "could not be read" in n),
                                  *problems]),
            "version": grading.version.get("version", "")}


def grade_batch(folder: Path, out: Path, regrade: Sequence[str] | None = None,
                allow_mixed_versions: bool = False,
                worker: Callable[..., report.Grading | None] | None = None,
                **options: Any) -> list[dict[str, Any]]:
    """Grade every submission of ``folder`` into ``out`` (``<student>/results.json``,
    scores.csv, students.csv, tests.csv and the diffs; see ``course/term/term.py``), or with
    ``regrade`` only the submissions it names, whose rows then replace theirs in the existing
    scores.csv. A regrade that would leave rows of another grader version raises ``TermError``
    before grading, unless ``allow_mixed_versions``. Returns the rows of the submissions graded
    now; prints the per-test failure table and whether every row carries one version.
    ``worker`` grades one submission in the batch's grading processes (``grade_to_file``; the
    tests put one in its place that dies)."""
    worker = worker or grade_to_file
    entries = term.entries_in(folder)
    chosen = term.select(entries, regrade) if regrade else entries
    root = options.get("root", REPO)
    current = grader_version(root)["version"]
    scores = out / term.SCORES_CSV
    old = term.read_scores(scores) if regrade else []
    if regrade and not allow_mixed_versions:
        term.refuse_mixed_versions(old, chosen, current, scores)
    starters = reference_starters(root)
    term.write_starters(out / term.DIFFS, starters)
    rows = []
    protected = [out, folder, *options.pop("protected", ())]
    for entry in chosen:  # one student cannot stop the batch: a failure becomes their row
        row = grade_entry(entry, out, starters, current, protected, worker, options)
        rows.append(row)
        print(f"{entry.student}: " + (f"{row['score']:g} / {row['max_score']:g}"
                                      if "max_score" in row else row["problem"]), flush=True)
    written = term.merge_rows(old, rows) if regrade else rows
    report.write_scores_csv(written, scores)
    students = term.student_rows(entries, written)
    term.write_students_csv(students, out / term.STUDENTS_CSV)
    print(term.summarize(out), flush=True)
    for warning in term.student_warnings(students):
        print(f"warning: {warning}", file=sys.stderr, flush=True)
    term.announce_versions(written)
    if current.startswith("unreleased-"):
        print(f"note: graded by this checkout ({current}), not by a release; for a term's "
              "grades use --release dist/release/autograder.zip (course/STAFF.md)",
              file=sys.stderr, flush=True)
    return rows


def release_argv(args: argparse.Namespace, out: Path) -> list[str]:
    """The batch's command line for the release's own grader (paths made absolute, since it
    runs from the release's folder)."""
    argv = ["--batch", str(args.submission.resolve()), "--out", str(out.resolve()),
            "--memory-limit-mb", str(args.memory_limit_mb), "--isolation", args.isolation]
    for flag, value in (("--jobs", args.jobs), ("--time-limit", args.time_limit),
                        ("--deadline", args.deadline)):
        if value is not None:
            argv += [flag, str(value)]
    for flag, values in (("--only", args.only), ("--regrade", args.regrade)):
        for value in values or ():
            argv += [flag, value]
    return argv + (["--allow-mixed-versions"] if args.allow_mixed_versions else [])


def batch_with_release(args: argparse.Namespace, out: Path) -> int:
    """``--batch --release``: the release's grader grades the batch; then every row of
    scores.csv must carry the release's version (exit status 1 where one does not, unless
    mixed versions were allowed)."""
    try:
        status, label = term.grade_with_release(args.release, release_argv(args, out))
    except term.TermError as problem:
        print(f"python -m course.grade: error: {problem}", file=sys.stderr)
        return 1
    if status != 0:
        return status
    agree, line = term.release_report(term.read_scores(out / term.SCORES_CSV), label)
    print(line, file=sys.stdout if agree else sys.stderr)
    return 0 if agree or args.allow_mixed_versions else 1


