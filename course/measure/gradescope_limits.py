"""Run a command under the limits of Gradescope's smallest autograder machine, and measure it.

    python -m course.gradescope_limits [--memory-mb 768] [--cpus 0.5] [--timeout 600] -- CMD...

Gradescope's smallest machine has 768 MB of memory and half a CPU, and stops a run after 10
minutes by default. This makes a cgroup with those limits (v1 or v2, as root), runs CMD in it,
kills everything in it at the timeout, and prints one JSON line: the wall time, the peak memory of
the whole group, whether the kernel killed something for memory, the exit status and whether the
time ran out. The cgroup is removed afterwards. A staff script (``course/STAFF.md``) that the
tooling's tests also use to check the autograder under those limits; Linux and root only.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

CGROUP = Path("/sys/fs/cgroup")


@dataclass
class Measured:
    seconds: float
    peak_memory_mb: float
    memory_limit_mb: int
    cpus: float
    out_of_memory_kills: int
    returncode: int | None
    timed_out: bool


class Limits:
    """A cgroup with a memory and a CPU limit; ``procs`` is the file a process joins it by."""

    def __init__(self, name: str, memory_mb: int, cpus: float) -> None:
        self.memory_bytes = memory_mb * 1024 * 1024
        period = 100_000
        quota = int(cpus * period)
        self.v2 = (CGROUP / "cgroup.controllers").exists()
        if self.v2:
            self.folders = [CGROUP / name]
            self.folders[0].mkdir()
            (self.folders[0] / "memory.max").write_text(str(self.memory_bytes))
            (self.folders[0] / "memory.swap.max").write_text("0")
            (self.folders[0] / "cpu.max").write_text(f"{quota} {period}")
        else:
            memory, cpu = CGROUP / "memory" / name, CGROUP / "cpu" / name
            memory.mkdir()
            cpu.mkdir()
            self.folders = [memory, cpu]
            (memory / "memory.limit_in_bytes").write_text(str(self.memory_bytes))
            swap = memory / "memory.memsw.limit_in_bytes"
            if swap.exists():
                swap.write_text(str(self.memory_bytes))
            (cpu / "cpu.cfs_period_us").write_text(str(period))
            (cpu / "cpu.cfs_quota_us").write_text(str(quota))

    def join_command(self, command: list[str]) -> list[str]:
        """``command`` started inside the cgroup: a shell joins it, then becomes the command."""
        joins = " && ".join(f"echo $$ > {folder / 'cgroup.procs'}" for folder in self.folders)
        return ["sh", "-c", f'{joins} && exec "$@"', "sh", *command]

    def pids(self) -> list[int]:
        text = (self.folders[0] / "cgroup.procs").read_text()
        return [int(pid) for pid in text.split()]

    def peak_mb(self) -> float:
        name = "memory.peak" if self.v2 else "memory.max_usage_in_bytes"
        try:
            return int((self.folders[0] / name).read_text()) / (1024 * 1024)
        except (OSError, ValueError):
            return float("nan")

    def oom_kills(self) -> int:
        name = "memory.events" if self.v2 else "memory.oom_control"
        try:
            for line in (self.folders[0] / name).read_text().splitlines():
                key, _, value = line.partition(" ")
                if key == "oom_kill":
                    return int(value)
        except (OSError, ValueError):
            pass
        return 0

    def kill_all(self) -> None:
        for _ in range(100):
            pids = self.pids()
            if not pids:
                return
            for pid in pids:
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
            time.sleep(0.05)

    def remove(self) -> None:
        self.kill_all()
        for folder in self.folders:
            for _ in range(50):
                try:
                    folder.rmdir()
                    break
                except OSError:
                    time.sleep(0.1)


def run_limited(command: list[str], *, memory_mb: int = 768, cpus: float = 0.5,
                timeout_s: float = 600.0, env: dict[str, str] | None = None,
                cwd: Path | None = None) -> Measured:
    """Run ``command`` under the limits and measure it (see the module docstring)."""
    limits = Limits(f"gradescope-limits-{os.getpid()}-{time.monotonic_ns()}", memory_mb, cpus)
    start = time.monotonic()
    timed_out = False
    try:
        process = subprocess.Popen(limits.join_command(command), env=env, cwd=cwd)
        try:
            returncode: int | None = process.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            timed_out = True
            limits.kill_all()
            returncode = process.wait()
        seconds = time.monotonic() - start
        limits.kill_all()  # whatever the command left behind
        return Measured(round(seconds, 1), round(limits.peak_mb(), 1), memory_mb, cpus,
                        limits.oom_kills(), returncode, timed_out)
    finally:
        limits.remove()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m course.gradescope_limits",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--memory-mb", type=int, default=768)
    parser.add_argument("--cpus", type=float, default=0.5)
    parser.add_argument("--timeout", type=float, default=600.0, metavar="SECONDS")
    parser.add_argument("command", nargs=argparse.REMAINDER, help="-- then the command")
    args = parser.parse_args(argv)
    command = args.command[1:] if args.command[:1] == ["--"] else args.command
    if not command:
        parser.error("give the command to run after --")
    if os.geteuid() != 0:
        parser.error("cgroups need root")
    measured = run_limited(command, memory_mb=args.memory_mb, cpus=args.cpus,
                           timeout_s=args.timeout)
    print(json.dumps(asdict(measured)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
