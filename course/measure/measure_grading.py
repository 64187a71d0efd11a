"""Measure what grading one submission costs: wall time and peak memory of the whole process tree.

    python -m course.measure_grading [--jobs 1 4] [--submission PATH] [--interval 0.1]

Grades the submission (default: the reference solution, this repository's ``trainer.py`` and
``run_episode.py``) once per ``--jobs`` value with ``python -m course.grade``, and samples the
grader and all its child processes from ``/proc`` every ``--interval`` seconds: the sum of their
resident set sizes (RSS: counts pages shared between processes, such as torch's libraries, once
per process, so it overstates) and of their proportional set sizes (PSS: shared pages split among
the processes that share them, closer to what a container's memory limit charges). It also
reports the CPU time of the whole tree (user and system, of every process the grader waited for):
on a grader with less CPU than this machine, the wall time is at least the CPU time divided by the
CPUs it gets. Prints one line per run with the 1-minute load average before and after, since
timings on a shared machine mean little without it. Linux only; a script for staff
(``course/STAFF.md``), not a test.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from course.grade.submission import STUDENT_FILES

REPO = Path(__file__).resolve().parents[2]


@dataclass
class Peak:
    rss_kb: int = 0
    pss_kb: int = 0
    processes: int = 0


def _children(pids: set[int]) -> set[int]:
    """Every live descendant of ``pids`` (and ``pids``), from the parent ids in /proc."""
    parent_of = {}
    for entry in os.scandir("/proc"):
        if not entry.name.isdigit():
            continue
        try:
            stat = Path(entry.path, "stat").read_text()
        except OSError:  # the process ended meanwhile
            continue
        # The command name is in parentheses and may hold spaces: the fields follow the last ')'.
        parent_of[int(entry.name)] = int(stat.rsplit(")", 1)[1].split()[1])
    tree = {pid for pid in pids if pid in parent_of}
    grew = True
    while grew:
        found = {pid for pid, parent in parent_of.items() if parent in tree} - tree
        tree |= found
        grew = bool(found)
    return tree


def _field_kb(path: Path, name: str) -> int:
    try:
        for line in path.read_text().splitlines():
            if line.startswith(name + ":"):
                return int(line.split()[1])
    except (OSError, ValueError, IndexError):
        pass
    return 0


def sample(root_pid: int) -> tuple[int, int, int]:
    """(RSS sum in kB, PSS sum in kB, processes) of the tree under ``root_pid`` right now."""
    tree = _children({root_pid})
    rss = sum(_field_kb(Path(f"/proc/{pid}/status"), "VmRSS") for pid in tree)
    pss = sum(_field_kb(Path(f"/proc/{pid}/smaps_rollup"), "Pss") for pid in tree)
    return rss, pss, len(tree)


def _watch(process: subprocess.Popen, peak: Peak, interval: float) -> None:
    while process.poll() is None:
        rss, pss, count = sample(process.pid)
        peak.rss_kb, peak.pss_kb = max(peak.rss_kb, rss), max(peak.pss_kb, pss)
        peak.processes = max(peak.processes, count)
        time.sleep(interval)


def measure(submission: Path, jobs: int, interval: float, extra: list[str]) -> dict[str, object]:
    """Grade ``submission`` once with ``--jobs jobs``; wall time, peaks, score and load."""
    with tempfile.TemporaryDirectory(prefix="measure-grading-") as folder:
        out = Path(folder) / "results.json"
        command = [sys.executable, "-m", "course.grade", str(submission), "--out", str(out),
                   "--jobs", str(jobs), *extra]
        load_before = os.getloadavg()[0]
        used_before = resource.getrusage(resource.RUSAGE_CHILDREN)
        start = time.monotonic()
        process = subprocess.Popen(command, cwd=REPO, stdout=subprocess.DEVNULL,
                                   stderr=subprocess.PIPE, text=True)
        peak = Peak()
        watcher = threading.Thread(target=_watch, args=(process, peak, interval), daemon=True)
        watcher.start()
        _, errors = process.communicate()
        wall = time.monotonic() - start
        watcher.join()
        # The grader waits for its children, so their CPU time is in its own, and its in ours.
        used = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = (used.ru_utime - used_before.ru_utime) + (used.ru_stime - used_before.ru_stime)
        score = None
        if out.is_file():
            score = sum(test["score"] for test in json.loads(out.read_text())["tests"])
        return {"jobs": jobs, "wall_s": round(wall, 1), "cpu_s": round(cpu, 1), "score": score,
                "peak_rss_mb": round(peak.rss_kb / 1024), "peak_pss_mb": round(peak.pss_kb / 1024),
                "peak_processes": peak.processes, "load_before": load_before,
                "load_after": os.getloadavg()[0], "returncode": process.returncode,
                "stderr": errors.strip()[-500:]}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m course.measure_grading",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--jobs", type=int, nargs="+", default=[1, 4],
                        help="the --jobs values to grade with, one run each (default: 1 4)")
    parser.add_argument("--submission", type=Path, default=None,
                        help="a zip or folder to grade (default: the reference solution)")
    parser.add_argument("--interval", type=float, default=0.1, help="seconds between samples")
    parser.add_argument("--only", action="append", default=[], metavar="PATTERN",
                        help="passed on to the grader (repeatable)")
    args = parser.parse_args(argv)
    if not Path("/proc/self/status").exists():
        parser.error("this script reads /proc: Linux only")
    extra = [item for pattern in args.only for item in ("--only", pattern)]
    with tempfile.TemporaryDirectory(prefix="reference-") as folder:
        submission = args.submission
        if submission is None:
            submission = Path(folder) / "reference"
            submission.mkdir()
            for name in STUDENT_FILES:
                (submission / name).write_bytes((REPO / name).read_bytes())
        print(f"grading {args.submission or 'the reference solution'} on {os.cpu_count()} CPUs",
              flush=True)
        for jobs in args.jobs:
            result = measure(submission, jobs, args.interval, extra)
            print(f"--jobs {jobs}: wall {result['wall_s']} s, CPU {result['cpu_s']} s, score "
                  f"{result['score']}, peak "
                  f"memory of the process tree: RSS sum {result['peak_rss_mb']} MB, PSS sum "
                  f"{result['peak_pss_mb']} MB, at most {result['peak_processes']} processes; "
                  f"1-minute load {result['load_before']:.2f} before, "
                  f"{result['load_after']:.2f} after", flush=True)
            if result["returncode"]:
                print(f"  the grader exited with {result['returncode']}: {result['stderr']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
