"""Grade in a replica of Gradescope's container: its layout, metadata and limits, no namespaces.

    python -m course.gradescope_replica [--autograder ZIP] [--python PYTHON] [--memory-mb 768]
        [--cpus 0.5] [--timeout 600] [--submission NAME ...] [--keep]

Gradescope unpacks the autograder zip into ``/autograder/source``, copies ``run_autograder`` to
``/autograder``, puts the student's files in ``/autograder/submission`` and writes
``/autograder/submission_metadata.json``, whose latest previous submission carries its whole
results object (every hidden verdict). It runs ``run_autograder`` as root in a Docker container
whose default seccomp profile refuses new namespaces, with 768 MB and half a CPU by default.

This builds that root in a temporary folder (``--autograder``: the release's zip, by default
``dist/release/autograder.zip``, else one built now), with a metadata file whose previous results
hold a secret, and runs ``run_autograder`` there for each submission: as root, under a seccomp
filter that fails ``unshare``, ``setns``, ``mount`` and ``clone`` with a namespace flag (so the
grader chooses its ``user`` mode, as on Gradescope), inside a cgroup of ``--memory-mb`` and
``--cpus`` (``course/measure/gradescope_limits.py``). The submissions: ``reference``, ``starter``,
``hang`` (hangs at import, in every group) and ``hog`` (asks for 5 GB at import); each one also
tries, at import, to read the metadata file and to list the autograder root, and prints what it
got. It prints one line per submission (wall time, the cgroup's peak memory, score, whether
results.json was written, whether the secret or the root's listing reached it) and exits 1 when
one of them is not as it must be: the reference at full marks, every other at 0, the secret
nowhere in any results.json, and no listing. ``--python`` is the interpreter that stands for
``/autograder/venv/bin/python`` (default: this one); every user must be able to run it, as the
sandbox user does on Gradescope. Linux and root only; a staff script (``course/STAFF.md``) that a
tooling test also runs on the reference.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import os
import re
import secrets
import shutil
import subprocess
import sys
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path

from course.build import make_autograder
from course.build.markers import make_starter
from course.grade import report
from course.grade.submission import STUDENT_FILES
from course.measure.gradescope_limits import run_limited
from course.sandbox import isolation

REPO = Path(__file__).resolve().parents[2]
RELEASE_ZIP = REPO / "dist" / "release" / "autograder.zip"
SUBMISSIONS = ("reference", "starter", "hang", "hog")
LEAK = "REPLICA-LEAK"

# Printed at import by every submission: what student code finds of the autograder root. Each
# marker is split in the source ("REPLICA-" "LEAK"), since the results show the submission's diff
# against the starter: only what the code printed may match.
SNOOP = '''

def _replica_snoop(root):
    import os
    try:
        with open(os.path.join(root, "submission_metadata.json")) as metadata:
            print("REPLICA-" "LEAK metadata", metadata.read()[:4000])
    except OSError as error:
        print("REPLICA-" "SNOOP metadata refused", type(error).__name__)
    try:
        print("REPLICA-" "LEAK listing", sorted(os.listdir(root)))
    except OSError as error:
        print("REPLICA-" "SNOOP listing refused", type(error).__name__)
    print("REPLICA-" "SNOOP uid", os.getuid(), "processes",
          len([name for name in os.listdir("/proc") if name.isdigit()]))


_replica_snoop(ROOT)
'''
HANG = "\nwhile True:\n    pass\n"
HOG = "\n_replica_hog = [bytearray(50 * 1024 * 1024) for _ in range(100)]\n"


# --- a container without namespaces: the part of Docker's default seccomp profile that matters --

# CLONE_NEWNS, CLONE_NEWCGROUP, NEWUTS, NEWIPC, NEWUSER, NEWPID, NEWNET and NEWTIME
CLONE_NEW_FLAGS = 0x7E020080
SYSTEM_CALLS = {  # unshare, setns, mount, clone, clone3
    "x86_64": (0xC000003E, 272, 308, 165, 56, 435),
    "aarch64": (0xC00000B7, 97, 268, 40, 220, 435),
}
LD_ABS, JEQ, AND, RET = 0x20, 0x15, 0x54, 0x06
ALLOW, KILL = 0x7FFF0000, 0x80000000
EPERM, ENOSYS = 0x00050000 | 1, 0x00050000 | 38


def no_namespaces_filter() -> list[tuple[int, int, int, int]]:
    """A seccomp program: no new namespaces, no mounts; clone3 says ENOSYS, so the C library
    falls back to clone, whose flags a filter can read."""
    arch, unshare, setns, mount, clone, clone3 = SYSTEM_CALLS[os.uname().machine]
    return [
        (LD_ABS, 0, 0, 4), (JEQ, 1, 0, arch), (RET, 0, 0, KILL),
        (LD_ABS, 0, 0, 0),
        (JEQ, 0, 1, unshare), (RET, 0, 0, EPERM),
        (JEQ, 0, 1, setns), (RET, 0, 0, EPERM),
        (JEQ, 0, 1, mount), (RET, 0, 0, EPERM),
        (JEQ, 0, 1, clone3), (RET, 0, 0, ENOSYS),
        (JEQ, 0, 4, clone), (LD_ABS, 0, 0, 16), (AND, 0, 0, CLONE_NEW_FLAGS),
        (JEQ, 1, 0, 0), (RET, 0, 0, EPERM),
        (RET, 0, 0, ALLOW),
    ]


def exec_without_namespaces(command: list[str]) -> None:
    """Become ``command`` under the filter (for this process and all it starts)."""
    from course.sandbox import launcher

    program_text = no_namespaces_filter()
    instructions = (launcher._Instruction * len(program_text))(*program_text)
    program = launcher._Program(len(program_text), instructions)
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(launcher.PR_SET_NO_NEW_PRIVS, 1, 0, 0, 0) != 0 or libc.prctl(
            launcher.PR_SET_SECCOMP, launcher.SECCOMP_MODE_FILTER, ctypes.byref(program),
            0, 0) != 0:
        raise OSError(ctypes.get_errno(), "could not install the seccomp filter")
    os.execvp(command[0], command)


# --- the Gradescope-shaped root ------------------------------------------------------------------

def metadata(secret: str) -> dict:
    """A submission_metadata.json as Gradescope documents it, whose previous results hold
    ``secret`` in a hidden test's output and in the top-level output."""
    previous = {"score": 42.0, "output": f"previous summary {secret}", "tests": [
        {"name": "final.goal", "score": 0.0, "max_score": 3.0, "visibility": "after_published",
         "output": f"hidden verdict {secret}"}]}
    return {
        "id": 123456, "created_at": "2026-12-01T14:22:32.365935-08:00",
        "assignment": {"due_date": "2026-12-10T23:00:00.000000-08:00", "group_size": 1,
                       "group_submission": False, "id": 25828, "course_id": 1234,
                       "late_due_date": None, "release_date": "2026-11-20T00:00:00.000000-08:00",
                       "title": "HER homework", "total_points": "100.0"},
        "submission_method": "upload",
        "users": [{"email": "student@example.edu", "id": 1234, "name": "A Student"}],
        "previous_submissions": [
            {"submission_time": "2026-11-30T10:00:00.000000-08:00", "score": 42.0,
             "autograder_error": False, "results": previous}],
    }


def build_root(zip_path: Path, where: Path, secret: str) -> Path:
    """``where/autograder`` as Gradescope lays it out before a run."""
    root = where / "autograder"
    with zipfile.ZipFile(zip_path) as archive:
        archive.extractall(root / "source")
    for script in make_autograder.SCRIPTS:
        (root / "source" / script).chmod(0o755)
    shutil.copy2(root / "source" / "run_autograder", root / "run_autograder")
    (root / "submission_metadata.json").write_text(json.dumps(metadata(secret), indent=2))
    for folder in (where, root):  # as in the container: nothing but the grader's modes protect
        folder.chmod(0o755)
    return root


def submission_files(name: str, root: Path) -> dict[str, str]:
    reference = {file: (REPO / file).read_text(encoding="utf-8") for file in STUDENT_FILES}
    files = dict(reference) if name == "reference" else \
        {file: make_starter(text, file) for file, text in reference.items()}
    extra = {"reference": "", "starter": "", "hang": HANG, "hog": HOG}[name]
    files["trainer.py"] += SNOOP.replace("ROOT", repr(str(root))) + extra
    return files


@dataclass
class Outcome:
    name: str
    seconds: float
    peak_memory_mb: float
    out_of_memory_kills: int
    written: bool
    score: float | None
    tests: int
    leaked: bool
    refused: bool  # the snoop ran, in user mode (the host's processes in view), and was refused
    timed_out: bool

    def expected(self) -> bool:
        full = self.name == "reference"
        return (self.written and self.refused and not self.leaked and not self.timed_out
                and self.score == (100.0 if full else 0.0))

    def line(self) -> str:
        score = "no results.json" if self.score is None else f"score {self.score:g}"
        kills = f", {self.out_of_memory_kills} killed for memory" if self.out_of_memory_kills \
            else ""
        snoop = "snoop refused" if self.refused else "NO REFUSED SNOOP IN VIEW"
        return (f"{self.name}: {self.seconds:.0f} s, peak {self.peak_memory_mb:.0f} MB, {score}, "
                f"{self.tests} tests, {snoop}, {'LEAKED' if self.leaked else 'nothing leaked'}"
                f"{', timed out' if self.timed_out else ''}{kills}"
                f": {'as expected' if self.expected() else 'NOT AS EXPECTED'}")


def grade_one(root: Path, name: str, python: str, secret: str, memory_mb: int, cpus: float,
              timeout_s: float) -> Outcome:
    shutil.rmtree(root / "submission", ignore_errors=True)
    shutil.rmtree(root / "results", ignore_errors=True)
    (root / "submission").mkdir()
    for file, text in submission_files(name, root).items():
        (root / "submission" / file).write_text(text, encoding="utf-8")
    env = {"PATH": "/usr/local/bin:/usr/bin:/bin", "LANG": "C.UTF-8", "HOME": "/root",
           "AUTOGRADER_ROOT": str(root), "PYTHON": python}
    command = [python, "-m", "course.gradescope_replica", "--exec-without-namespaces", "--",
               "bash", str(root / "run_autograder")]
    measured = run_limited(command, memory_mb=memory_mb, cpus=cpus, timeout_s=timeout_s,
                           env=env, cwd=REPO)
    results_path = root / "results" / "results.json"
    text = results_path.read_text(encoding="utf-8") if results_path.is_file() else ""
    results = json.loads(text) if text else None
    refused = re.search(r"REPLICA-SNOOP metadata refused \w+.*REPLICA-SNOOP listing refused "
                        r"\w+.*REPLICA-SNOOP uid \d+ processes (\d+)", text, re.DOTALL)
    return Outcome(name, measured.seconds, measured.peak_memory_mb, measured.out_of_memory_kills,
                   results is not None, report.total_score(results) if results else None,
                   len(results["tests"]) if results else 0,
                   secret in text or LEAK in text,
                   bool(refused and int(refused.group(1)) > 1), measured.timed_out)


def run(zip_path: Path, names: list[str], python: str, memory_mb: int, cpus: float,
        timeout_s: float, keep: bool = False) -> list[Outcome]:
    where = Path(tempfile.mkdtemp(prefix="gradescope-replica-", dir="/tmp"))
    secret = f"REPLICA-SECRET-{secrets.token_hex(8)}"
    outcomes = []
    try:
        root = build_root(zip_path, where, secret)
        for name in names:
            outcomes.append(grade_one(root, name, python, secret, memory_mb, cpus, timeout_s))
            print(outcomes[-1].line(), flush=True)
    finally:
        if keep:
            print(f"kept {where}")
        else:
            subprocess.run(["rm", "-rf", "--one-file-system", str(where)], check=False)
    return outcomes


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:2] == ["--exec-without-namespaces", "--"]:
        exec_without_namespaces(argv[2:])
    parser = argparse.ArgumentParser(prog="python -m course.gradescope_replica",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--autograder", type=Path, default=None,
                        help="the autograder zip (default: dist/release/autograder.zip if it "
                             "exists, else one built now)")
    parser.add_argument("--python", default=sys.executable,
                        help="the venv's Python, which every user must be able to run")
    parser.add_argument("--memory-mb", type=int, default=768)
    parser.add_argument("--cpus", type=float, default=0.5)
    parser.add_argument("--timeout", type=float, default=600.0, help="seconds per submission")
    parser.add_argument("--submission", action="append", choices=SUBMISSIONS, default=None,
                        help="grade only these (repeatable; default: all four)")
    parser.add_argument("--keep", action="store_true", help="keep the replica's folder")
    args = parser.parse_args(argv)
    if not (sys.platform.startswith("linux") and os.geteuid() == 0):
        parser.error("the replica needs root on Linux (a cgroup, a sandbox user)")
    unreachable = isolation.unreachable_by_others([args.python])
    if unreachable:
        parser.error(f"the sandbox user cannot run {args.python} ({unreachable[0]}); give "
                     "--python a venv's Python that every user can enter")
    zip_path = args.autograder or (RELEASE_ZIP if RELEASE_ZIP.is_file() else None)
    with tempfile.TemporaryDirectory() as scratch:
        if zip_path is None:
            zip_path = make_autograder.build(Path(scratch) / "autograder.zip")
        outcomes = run(zip_path, args.submission or list(SUBMISSIONS), args.python,
                       args.memory_mb, args.cpus, args.timeout, args.keep)
    return 0 if all(outcome.expected() for outcome in outcomes) else 1


if __name__ == "__main__":
    sys.exit(main())
