"""Prove the Gradescope autograder from nothing installed: setup.sh, then run_autograder.

    python -m course.check_autograder [--python PYTHON ...] [--keep] [--resolve-only]

For each interpreter: build the autograder zip, unpack it under a temporary folder that stands for
``/autograder`` (``AUTOGRADER_ROOT``), make a bare venv of that Python (no packages) and run
``setup.sh`` from it, as Gradescope would, so it installs torch, ``requirements.txt`` and checks
itself. Then ``run_autograder`` grades the reference (it must get full marks) and the handout's
starter (it must get 0), each from ``submission/`` into ``results/results.json``. It prints the
time of each step and exits 1 at the first failure.

torch comes from pip's configured indexes here (``TORCH_INDEX_URL=""``), not from PyTorch's CPU
index, which Gradescope's image reaches and this machine may not. Installing takes minutes, so
this is a script, not a test of the pytest suite; course/README.md reports its runs.

Where no CPU build of torch can be installed for an interpreter, ``--resolve-only`` checks less:
that every pin of ``requirements.txt`` resolves to wheels for that Python (``pip install
--dry-run --only-binary :all:`` from a bare venv), without installing or grading.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
import zipfile
from pathlib import Path

from course.build import make_autograder
from course.build.markers import make_starter
from course.grade import report
from course.grade.submission import STUDENT_FILES

REPO = Path(__file__).resolve().parents[2]


class CheckFailed(Exception):
    pass


def run_step(what: str, command: list[str], env: dict[str, str], log: Path,
             timeout_s: float) -> float:
    """Run ``command``, its output appended to ``log``; returns its seconds or raises."""
    start = time.monotonic()
    with log.open("a", encoding="utf-8") as out:
        out.write(f"\n=== {what}: {' '.join(command)}\n")
        out.flush()
        try:
            done = subprocess.run(command, env=env, stdout=out, stderr=subprocess.STDOUT,
                                  stdin=subprocess.DEVNULL, timeout=timeout_s)
        except subprocess.TimeoutExpired:
            raise CheckFailed(f"{what}: still running after {timeout_s:g} s (see {log})") from None
    seconds = time.monotonic() - start
    if done.returncode != 0:
        raise CheckFailed(f"{what}: exit status {done.returncode} (see {log})")
    print(f"  {what}: {seconds:.0f} s", flush=True)
    return seconds


def grade_with_run_autograder(root: Path, files: dict[str, str], env: dict[str, str],
                              log: Path, what: str) -> tuple[float, float]:
    """(total score, seconds) of one submission graded by ``run_autograder``."""
    submission = root / "submission"
    if submission.exists():
        for old in submission.iterdir():
            old.unlink()
    submission.mkdir(exist_ok=True)
    for name, text in files.items():
        (submission / name).write_text(text, encoding="utf-8")
    seconds = run_step(f"run_autograder, {what}", ["bash", str(root / "source" / "run_autograder")],
                       env, log, timeout_s=900)
    results = json.loads((root / "results" / "results.json").read_text(encoding="utf-8"))
    return report.total_score(results), seconds


def check(python: str, work: Path) -> dict[str, float]:
    """Set up and grade with one interpreter under ``work``; returns the seconds of each step."""
    root = work / "autograder"
    log = work / "log.txt"
    with zipfile.ZipFile(make_autograder.build(work / "autograder.zip")) as archive:
        archive.extractall(root / "source")
    for script in make_autograder.SCRIPTS:
        (root / "source" / script).chmod(0o755)
    env = {name: value for name, value in os.environ.items()
           if not name.startswith(("VIRTUAL_ENV", "PYTHON", "PYTEST"))}
    env["PATH"] = os.pathsep.join(part for part in env.get("PATH", "").split(os.pathsep)
                                  if "/.venv" not in part)
    times = {"bare venv": run_step("bare venv", [python, "-m", "venv", str(work / "bare")], env,
                                   log, timeout_s=300)}
    env.update(AUTOGRADER_ROOT=str(root), BASE_PYTHON=str(work / "bare" / "bin" / "python"),
               TORCH_INDEX_URL="")
    times["setup.sh"] = run_step("setup.sh", ["bash", str(root / "source" / "setup.sh")], env,
                                 log, timeout_s=3600)
    reference = {name: (REPO / name).read_text(encoding="utf-8") for name in STUDENT_FILES}
    starters = {name: make_starter(text, name) for name, text in reference.items()}
    env.pop("BASE_PYTHON")
    score, times["grade reference"] = grade_with_run_autograder(root, reference, env, log,
                                                                "reference")
    if score != 100:
        raise CheckFailed(f"the reference scored {score:g}, not 100 (see {root / 'results'})")
    score, times["grade starter"] = grade_with_run_autograder(root, starters, env, log, "starter")
    if score != 0:
        raise CheckFailed(f"the starter scored {score:g}, not 0 (see {root / 'results'})")
    return times


def resolve(python: str, work: Path) -> dict[str, float]:
    """``--resolve-only``: do requirements.txt's pins resolve to wheels for this Python?"""
    log = work / "log.txt"
    env = {name: value for name, value in os.environ.items()
           if not name.startswith(("VIRTUAL_ENV", "PYTHON", "PYTEST"))}
    times = {"bare venv": run_step("bare venv", [python, "-m", "venv", str(work / "bare")], env,
                                   log, timeout_s=300)}
    report_path = work / "resolved.json"
    times["resolve"] = run_step(
        "resolve requirements.txt",
        [str(work / "bare" / "bin" / "python"), "-m", "pip", "install", "--dry-run", "--quiet",
         "--ignore-installed", "--only-binary", ":all:", "-r", str(REPO / "requirements.txt"),
         "--report", str(report_path)], env, log, timeout_s=1800)
    resolved = {item["metadata"]["name"]: item["metadata"]["version"]
                for item in json.loads(report_path.read_text(encoding="utf-8"))["install"]}
    print("  resolved: " + ", ".join(f"{name} {resolved.get(name, 'MISSING')}"
                                     for name in ("torch", "numpy", "gymnasium", "mujoco")),
          flush=True)
    return times


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m course.check_autograder",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--python", action="append", default=None,
                        help="an interpreter to check with (repeatable; default: python3.11)")
    parser.add_argument("--keep", action="store_true", help="keep the temporary folders")
    parser.add_argument("--resolve-only", action="store_true",
                        help="only check that requirements.txt resolves to wheels")
    args = parser.parse_args(argv)
    failed = False
    for python in args.python or ["python3.11"]:
        work = Path(tempfile.mkdtemp(prefix="check-autograder-"))
        version = subprocess.run([python, "-c", "import sys; print(sys.version.split()[0])"],
                                 capture_output=True, text=True).stdout.strip() or "?"
        print(f"{python} (Python {version}), in {work}:", flush=True)
        try:
            times = resolve(python, work) if args.resolve_only else check(python, work)
        except CheckFailed as failure:
            print(f"  FAILED: {failure}", flush=True)
            failed = True
            continue
        what = "requirements resolve" if args.resolve_only else "reference 100, starter 0"
        print(f"  passed: {what}; {sum(times.values()):.0f} s in all", flush=True)
        if not args.keep:
            subprocess.run(["rm", "-rf", str(work)], check=False)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
