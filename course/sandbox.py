"""Run probes of student code in a child process with a wall-time and a memory limit.

The child is ``probe.py`` in a fresh interpreter, working in the submission's workspace. It gets
its own session, so on timeout the whole process group it may have spawned is killed. Its output
(the student's prints) is read through a pipe as it comes and only the first ``OUTPUT_CAP`` bytes
are kept, so a flood of output neither blocks the child nor fills memory. What the probes recorded
comes back as JSON lines in a file, which ``run_probes`` parses; nothing from the child is trusted
to say whether a test passed.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

PROBE_SCRIPT = Path(__file__).resolve().parent / "probe.py"
OUTPUT_CAP = 20_000  # bytes of the child's stdout and stderr kept for the report


@dataclass
class ChildRun:
    """What came back from one child process."""

    records: dict[str, dict[str, Any]] = field(default_factory=dict)  # probe id -> final record
    started: list[str] = field(default_factory=list)  # probe ids in the order they started
    timed_out: bool = False
    returncode: int | None = None
    output: str = ""  # the first OUTPUT_CAP bytes of stdout and stderr, decoded
    output_bytes: int = 0  # how many bytes the child wrote in all
    seconds: float = 0.0
    time_limit_s: float = 0.0
    memory_limit_mb: int = 0


class _CappedReader(threading.Thread):
    """Drains a pipe to its end, keeping the first ``cap`` bytes and counting the rest."""

    def __init__(self, pipe: Any, cap: int) -> None:
        super().__init__(daemon=True)
        self.pipe, self.cap = pipe, cap
        self.kept = bytearray()
        self.total = 0

    def run(self) -> None:
        fd = self.pipe.fileno()
        while chunk := os.read(fd, 65536):
            self.total += len(chunk)
            if len(self.kept) < self.cap:
                self.kept += chunk[: self.cap - len(self.kept)]


def _kill_group(process: subprocess.Popen) -> None:
    """Kill the child and everything it started in its session (not available on Windows)."""
    try:
        if hasattr(os, "killpg"):
            os.killpg(process.pid, signal.SIGKILL)
        else:
            process.kill()
    except (ProcessLookupError, PermissionError):
        pass


def child_environment(workspace: Path) -> dict[str, str]:
    env = dict(os.environ)
    for name in list(env):
        if name.startswith(("PYTEST", "COV_")):
            del env[name]
    env.update(
        PYTHONPATH=str(workspace),  # the student's modules and the reference's, nothing else
        PYTHONHASHSEED="0",
        PYTHONDONTWRITEBYTECODE="1",
        PYTHONUNBUFFERED="1",
        OMP_NUM_THREADS="1",  # small networks run no faster on more threads; fewer is lighter
        MKL_NUM_THREADS="1",
        MPLBACKEND="Agg",
    )
    return env


def run_probes(workspace: Path, probes: list[dict[str, Any]], *, time_limit_s: float,
               memory_limit_mb: int, fallback_run_episode: Path | None = None) -> ChildRun:
    """Run ``probes`` (``{"id", "kind", "args", "seed"}``) in one child process in ``workspace``."""
    run = ChildRun(time_limit_s=time_limit_s, memory_limit_mb=memory_limit_mb)
    with tempfile.TemporaryDirectory(prefix="probe-") as private:
        private_dir = Path(private)
        # The script runs from its own folder, so the child's sys.path holds the workspace and
        # this folder only, never the grader's modules.
        script = private_dir / "probe.py"
        shutil.copyfile(PROBE_SCRIPT, script)
        request = {"probes": probes, "memory_limit_mb": memory_limit_mb,
                   "fallback_run_episode": str(fallback_run_episode or "") or None}
        request_path = private_dir / "request.json"
        request_path.write_text(json.dumps(request), encoding="utf-8")
        records_path = private_dir / "records.jsonl"
        records_path.touch()

        start = time.monotonic()
        process = subprocess.Popen(
            [sys.executable, str(script), str(request_path), str(records_path)],
            cwd=workspace, env=child_environment(workspace), stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True,
        )
        reader = _CappedReader(process.stdout, OUTPUT_CAP)
        reader.start()
        try:
            run.returncode = process.wait(timeout=time_limit_s)
        except subprocess.TimeoutExpired:
            run.timed_out = True
        # Also after a normal exit: nothing the student's code started may outlive the probe.
        _kill_group(process)
        if run.timed_out:
            run.returncode = process.wait()
        run.seconds = time.monotonic() - start
        reader.join(timeout=5)  # a grandchild that left the session might hold the pipe open
        process.stdout.close()
        run.output = reader.kept.decode("utf-8", errors="replace")
        run.output_bytes = reader.total

        for line in records_path.read_text(encoding="utf-8", errors="replace").splitlines():
            try:
                record = json.loads(line)
                probe_id = record["id"]
            except (ValueError, KeyError, TypeError):
                continue  # a line cut short when the child was killed
            if record.get("event") == "start":
                run.started.append(probe_id)
            else:
                run.records[probe_id] = record
    return run
