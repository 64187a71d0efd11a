"""Course tooling: the autograder zip holds exactly the course files grading runs."""

import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from course.build import make_autograder
from course.grade import report
from course.grade.submission import STUDENT_FILES

pytestmark = pytest.mark.slow  # grades submissions end to end

REPO = Path(__file__).resolve().parents[2]
# The staff's commands (course/<command>.py) and the modules they run.
STAFF_SCRIPTS = ("release.py", "make_handout.py", "make_autograder.py", "check_autograder.py",
                 "measure_grading.py", "gradescope_limits.py", "grading_summary.py",
                 "similarity.py", "one_slip.py", "nonsense.py", "build/release.py",
                 "build/make_handout.py", "build/make_autograder.py", "build/check_autograder.py",
                 "measure/measure_grading.py", "measure/gradescope_limits.py",
                 "measure/gradescope_replica.py", "docs/grading_summary.py",
                 "docs/one_slip.py", "docs/nonsense.py", "docs/graded_tables.py",
                 "term/similarity.py")

# Stands in for the venv's python in run_autograder: records every file the grader opens and
# every file it hands to a child, then runs ``-m MODULE`` as python would, without the staff-only
# packages. -B writes no bytecode, so each import reads its .py (the unpacked zip has none yet).
AUDITED_PYTHON = '''\
import atexit, os, runpy, sys

seen = set()


def record(event, args):
    if event == "open" and isinstance(args[0], (str, os.PathLike)):
        seen.add(os.path.realpath(os.fspath(args[0])))
    elif event == "subprocess.Popen" and isinstance(args[1], (list, tuple)):
        seen.update(os.path.realpath(os.fspath(arg)) for arg in args[1]
                    if isinstance(arg, (str, os.PathLike)))


def write():
    with open(os.environ["AUDIT_LOG"], "w") as log:
        # Only files that exist: the import system also tries bytecode that is not there.
        log.write("\\n".join(sorted(path for path in seen if os.path.isfile(path))))


# As on Gradescope, where setup.sh installs only the students' requirements.txt.
for staff_only in ("yaml", "copydetect"):
    sys.modules[staff_only] = None  # importing it raises ImportError
assert sys.argv[1] == "-m"
module, sys.argv = sys.argv[2], [sys.argv[2], *sys.argv[3:]]
sys.path[0] = os.getcwd()  # as with python -m: the grader's root, not this file's folder
atexit.register(write)
sys.addaudithook(record)
runpy.run_module(module, run_name="__main__", alter_sys=True)
'''


def unpacked(tmp_path: Path) -> tuple[Path, set[str]]:
    """The autograder zip, unpacked as /autograder/source; returns the root and its names."""
    root = tmp_path / "autograder"
    with zipfile.ZipFile(make_autograder.build(tmp_path / "autograder.zip")) as archive:
        archive.extractall(root / "source")
        names = set(archive.namelist())
    (root / "source" / "run_autograder").chmod(0o755)
    return root, names


def test_staff_scripts_and_pages_stay_out_of_the_zip(tmp_path):
    _, names = unpacked(tmp_path)
    course_files = {name for name in names if name.startswith("course/")}
    assert course_files == {*make_autograder.grading_modules(), *make_autograder.GRADING_DATA}
    assert not {f"course/{script}" for script in STAFF_SCRIPTS} & names
    assert not {name for name in course_files
                if name.endswith((".md", ".txt")) or name.startswith("course/tests/")}


def audited_run(python: Path, log: Path, *args: str, cwd: Path) -> set[str]:
    """Run ``python -m course.grade ARGS`` from the unpacked zip; the files it opened."""
    done = subprocess.run([str(python), "-m", "course.grade", *args], cwd=cwd,
                          env=dict(os.environ, AUDIT_LOG=str(log)), capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-3000:]
    return set(log.read_text().splitlines())


def test_grading_from_the_zip_reads_exactly_its_course_files(tmp_path):
    # What the zip's grader runs: run_autograder's grading, and the two commands a TA runs with
    # a release (the table of tests, and a batch, as --release runs the release's own grader).
    root, names = unpacked(tmp_path)
    (tmp_path / "audited.py").write_text(AUDITED_PYTHON)
    python = tmp_path / "python"
    python.write_text(f'#!/bin/sh\nexec "{sys.executable}" -B "{tmp_path / "audited.py"}" "$@"\n')
    python.chmod(0o755)
    (root / "submission").mkdir()
    for name in STUDENT_FILES:
        (root / "submission" / name).write_text((REPO / name).read_text())
    log = tmp_path / "opened.txt"
    env = dict(os.environ, AUTOGRADER_ROOT=str(root), PYTHON=str(python), AUDIT_LOG=str(log),
               GRADER_ARGS="--only final.copies")
    done = subprocess.run(["bash", str(root / "source" / "run_autograder")], env=env,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    results = json.loads((root / "results" / "results.json").read_text())
    assert report.total_score(results) > 0, results["output"]  # it graded, from the zip alone
    opened = set(log.read_text().splitlines())
    opened |= audited_run(python, tmp_path / "list.txt", "--list", cwd=root / "source")
    export = tmp_path / "export"
    (export / "ada").mkdir(parents=True)
    for name in STUDENT_FILES:
        (export / "ada" / name).write_text((REPO / name).read_text())
    opened |= audited_run(python, tmp_path / "batch.txt", "--batch", str(export), "--out",
                          str(tmp_path / "grades"), "--only", "final.copies", "--jobs", "1",
                          cwd=root / "source")
    course = os.path.realpath(root / "source" / "course") + os.sep
    used = {path[len(course):] for path in opened if path.startswith(course)}
    shipped = {name.removeprefix("course/") for name in names if name.startswith("course/")}
    assert used == shipped


if __name__ == "__main__":
    sys.exit(pytest.main([__file__, "-q"]))
