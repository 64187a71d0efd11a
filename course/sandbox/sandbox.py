"""Run probes of student code in a sandboxed child process with a wall-time and a memory limit.

The child runs ``probe.py``, forked from this process's launcher (``launcher.py``, which imported
NumPy and torch before any student code), working in the submission's workspace, in the
isolation ``course/sandbox/isolation.py`` chose: its own namespaces and a dedicated user where the
machine allows, so it sees neither the grader's files nor the network. Its output (the student's
prints) is read through a pipe as it comes and only the first ``OUTPUT_CAP`` bytes are kept, so
a flood of output neither blocks the child nor fills memory. When the child ends, or its time is
up, every process it started is killed (``isolation.sweep``) before anything it wrote is read.

The request goes to the child on its standard input, which it reads to the end before any student
code is imported; nothing of it is on the command line or on disk. The records come back through
an inherited file descriptor of a file that is already deleted (``tempfile.TemporaryFile``): it
has no path that student code could find and write, and the child moves it to a random
descriptor number, close-on-exec, before importing student code. Every record carries a random
token of this run, and ``run_probes`` accepts a record only for a probe the request asked for, in
the order asked, once, and reads at most ``RECORDS_CAP`` bytes of them. Nothing from the child is
trusted to say whether a test passed: the records are data that the checks judge, and what can be
recomputed here is (see ``graded_tests.training``).
"""

from __future__ import annotations

import json
import os
import secrets
import select
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from course.sandbox import isolation, scratch
from course.sandbox.isolation import Isolation
from course.sandbox.limits import LIMITS, OUTPUT_CAP, RECORD_VALUES_CAP, RECORDS_CAP

PROBE_SCRIPT = Path(__file__).resolve().parents[1] / "grade" / "probe.py"
LAUNCH_FAILED = 125  # launcher.py's exit status when the sandbox could not be built


@dataclass
class ChildRun:
    """What came back from one child process."""

    # probe id -> its final record: the line as read (parsed by ``record``), or a dict
    records: dict[str, bytes | dict[str, Any]] = field(default_factory=dict)
    started: list[str] = field(default_factory=list)  # probe ids in the order they started
    timed_out: bool = False
    returncode: int | None = None
    output: str = ""  # the first OUTPUT_CAP bytes of stdout and stderr, decoded
    output_bytes: int = 0  # how many bytes the child wrote in all
    seconds: float = 0.0
    time_limit_s: float = 0.0
    memory_limit_mb: int = 0
    rejected: str | None = None  # why records stopped being accepted (out of order, forged)
    stopped: str | None = None  # which limit the grader stopped the child at (its disk)
    not_run: str | None = None  # why the child was never started (the total deadline)

    def record(self, probe_id: str) -> dict[str, Any] | None:
        """The final record of ``probe_id``, parsed anew on each call; None if there is none."""
        found = self.records.get(probe_id)
        return json.loads(found) if isinstance(found, bytes) else found

    def release(self, probe_id: str) -> None:
        """Let go of the record of ``probe_id`` (every test that reads it is judged)."""
        self.records.pop(probe_id, None)


def json_values(line: bytes) -> int:
    """An upper bound of the JSON values (object keys included) that ``line`` parses into,
    counted without parsing: every value but the first follows a ``[``, ``{``, ``,`` or ``:``
    (those inside strings make it only larger)."""
    return 1 + sum(line.count(mark) for mark in (b"[", b"{", b",", b":"))


_PARSING = threading.Lock()  # one child's line parsed at a time, whatever --jobs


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


def accept_records(lines: list[bytes], probe_ids: list[str], token: str, run: ChildRun) -> None:
    """Fill ``run.started`` and ``run.records`` from the child's lines: a start and then one final
    record for each probe, in the order asked, carrying this run's token. The first line that
    breaks that order ends what is accepted, and ``run.rejected`` says why."""
    position = 0  # index in probe_ids of the next probe allowed to start
    open_probe: str | None = None  # the probe started and not yet finished
    values = 0
    for line in lines:
        values += json_values(line)
        if values > RECORD_VALUES_CAP:
            run.rejected = (f"more than {RECORD_VALUES_CAP:,} JSON values of records, the most "
                            "the grader parses from one process (the largest an honest "
                            "submission needs is about 680,000; is something far bigger than "
                            "asked returned or added?)")
            return
        try:
            with _PARSING:
                record = json.loads(line)
            probe_id, event = record["id"], record["event"]
        except (ValueError, KeyError, TypeError, RecursionError):
            continue  # a line cut short when the child was killed, or nested past parsing
        if record.get("token") != token:
            run.rejected = "a record without this run's token (not written by the grader's probe)"
            return
        if event == "start":
            if open_probe is not None or position >= len(probe_ids) \
                    or probe_id != probe_ids[position]:
                run.rejected = f"a start of probe {probe_id!r} out of the order asked"
                return
            open_probe = probe_id
            position += 1
            run.started.append(probe_id)
        else:
            if probe_id != open_probe:
                run.rejected = f"a record of probe {probe_id!r}, which was not running"
                return
            run.records[probe_id] = line  # parsed again when a test reads it
            open_probe = None


class _DiskWatchdog(threading.Thread):
    """Kills the child once it holds more than ``LIMITS.disk_mb`` on disk (``user`` mode has no
    mount to bound its workspace and the machine's /tmp; a namespace sandbox's /tmp is a tmpfs of
    its own, and its workspace is watched here too), and says so in ``run.stopped``."""

    def __init__(self, run: ChildRun, process: subprocess.Popen, workspace: Path,
                 uid: int | None, namespace: str | None, shared: bool,
                 excluded: set[tuple[int, int]]) -> None:
        super().__init__(daemon=True)
        self.run_, self.process, self.workspace = run, process, workspace
        self.uid, self.namespace, self.shared, self.excluded = uid, namespace, shared, excluded
        self.done = threading.Event()

    def run(self) -> None:
        while not self.done.wait(LIMITS.disk_poll_s):
            if self.over_limit():
                return
        # Once more after the child ended: what it made between the last count and its exit
        # counts too, so the verdict does not depend on when the count ran.
        self.over_limit()

    def over_limit(self) -> bool:
        """Count what the child holds; past a limit, stop it, say why and return True."""
        try:
            used = isolation.disk_bytes(self.workspace, self.uid, self.namespace,
                                        shared=self.shared, excluded=self.excluded)
            why = None if used <= LIMITS.disk_mb * 1024 * 1024 else (
                f"your code had more than {LIMITS.disk_mb} MB on disk (the disk "
                "limit, for the workspace and temporary files together); does it write "
                "files in a loop?")
        except isolation.TooDeep:
            why = (f"your code made folders nested more than "
                   f"{LIMITS.folder_depth} deep (the folder depth limit, so that "
                   "the disk limit can be checked)")
        except Exception as error:  # what cannot be counted is not let through
            why = f"the grader could not count what your code holds on disk ({error})"
        if why:
            self.run_.stopped = why
            _kill_group(self.process)
            isolation.sweep(self.uid, self.namespace)
        return why is not None


class SandboxFailed(Exception):
    """The sandbox itself could not start: a fault of the grading machine, not of the code."""


class _ForkedChild:
    """A child forked by the launcher, as ``run_probes`` uses a ``subprocess.Popen``: its pid (the
    leader of its own process group), its stdin and stdout, and its exit code, which the
    launcher writes to a pipe when the child has ended. The launcher keeps the ended child a
    zombie, so its pid and process group stay taken until ``release``: a kill by the group never
    reaches a process that took the number since."""

    def __init__(self, launcher: Launcher, pid: int, stdin: int, stdout: int,
                 status: int) -> None:
        self._launcher = launcher
        self.pid = pid
        self.stdin = os.fdopen(stdin, "wb")
        self.stdout = os.fdopen(stdout, "rb")
        self._status = status
        self.returncode: int | None = None

    def wait(self, timeout: float | None = None) -> int:
        if self.returncode is not None:
            return self.returncode
        ready, _, _ = select.select([self._status], [], [], timeout)
        if not ready:
            raise subprocess.TimeoutExpired("probe", timeout)
        data = b""
        while len(data) < 4 and (chunk := os.read(self._status, 4 - len(data))):
            data += chunk
        os.close(self._status)
        # No exit code: the launcher died, and the child with it (its parent-death signal).
        self.returncode = (int.from_bytes(data, "little", signed=True) if len(data) == 4
                           else -signal.SIGKILL)
        return self.returncode

    def release(self) -> None:
        """The grader is done with this child (killed, waited for, swept)."""
        self._launcher.release(self.pid)


class Launcher:
    """A launcher of this grading process (``launcher.py``, the process every child is forked
    from): started at the first child, ended when this process exits (it sees its control
    socket close). ``preload``: it imports NumPy and torch first, for children that it forks
    and that run the probe in place; a child that execs a fresh interpreter needs none."""

    def __init__(self, preload: bool) -> None:
        self._preload = preload
        self._lock = threading.Lock()
        self._process: subprocess.Popen | None = None
        self._control: socket.socket | None = None

    def _start(self) -> None:
        ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        self._process = subprocess.Popen(
            isolation.launcher_command(theirs.fileno(), preload=self._preload),
            pass_fds=(theirs.fileno(),), stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE, cwd="/", env=isolation.launcher_environment(),
            start_new_session=True)
        theirs.close()
        ours.settimeout(LAUNCHER_START_S)
        try:
            ready = ours.recv(16)
        except OSError:
            ready = b""
        if ready != b"ready":
            self._process.kill()
            _, errors = self._process.communicate()
            ours.close()
            self._process = None
            raise SandboxFailed("the sandbox's launcher did not start: "
                                + (errors.decode(errors="replace").strip()[-500:] or "no output"))
        self._process.stderr.close()
        ours.settimeout(LAUNCHER_REPLY_S)
        self._control = ours

    def fork(self, plan: dict, stdin: int, output: int, records: int) -> tuple[int, int]:
        """Fork a child that runs ``plan`` with ``stdin``, ``output`` (stdout and stderr) and
        ``records``; returns its pid and the pipe its exit code will come through. This
        process's copies of ``stdin`` and ``output`` are closed here."""
        plan_read, plan_write = os.pipe()
        status_read, status_write = os.pipe()
        os.write(plan_write, json.dumps(plan).encode("utf-8"))  # well under a pipe's buffer
        os.close(plan_write)
        reply = b""
        try:
            with self._lock:
                if self._control is None or self._process.poll() is not None:
                    self._start()
                try:
                    socket.send_fds(self._control, [b"fork"],
                                    [stdin, output, records, plan_read, status_write])
                    reply = self._control.recv(8)
                except OSError as error:
                    self._control = None
                    raise SandboxFailed(f"the sandbox's launcher is gone ({error})") from None
        finally:
            for fd in (stdin, output, plan_read, status_write):
                os.close(fd)
        pid = int.from_bytes(reply, "little") if len(reply) == 8 else 0
        if pid <= 0:
            os.close(status_read)
            raise SandboxFailed("the sandbox's launcher could not fork a child")
        return pid, status_read

    def release(self, pid: int) -> None:
        with self._lock:
            if self._control is not None:
                try:
                    self._control.sendall(b"release %d" % pid)
                except OSError:
                    self._control = None  # gone, and its zombies with it


LAUNCHER_START_S = 120  # importing torch from a cold disk
LAUNCHER_REPLY_S = 60  # a fork answers in milliseconds; past this the launcher is stuck
# One per kind, for the life of this process: children that run the probe in place, and those
# that exec it (``user-namespaces``: there the child keeps the grader's uid outside, and an
# interpreter it did not exec inside its read-only view would be its own to chmod, through
# /proc/self/exe).
_LAUNCHERS = {True: Launcher(preload=True), False: Launcher(preload=False)}


def _start(isolation_: Isolation, private: Path, workspace: Path, slot: int,
           records_fd: int) -> subprocess.Popen | _ForkedChild:
    """Start the probe in ``workspace`` as ``isolation_`` says, its stdin and stdout piped."""
    probe_folder = private / "probe"
    probe_folder.mkdir()
    shutil.copyfile(PROBE_SCRIPT, probe_folder / "probe.py")
    os.chmod(private, 0o711)  # the sandbox user may pass through, not list
    os.chmod(probe_folder, 0o755)
    if isolation_.uses_namespaces:
        root = private / "root"
        root.mkdir()
        plan = isolation.plan(isolation_, root=root, probe_folder=probe_folder,
                              workspace=workspace, records_fd=records_fd, slot=slot)
    elif isolation_.drops_user:  # "user" mode: the fork drops the user and the network
        tmp = workspace / ".tmp"
        tmp.mkdir(exist_ok=True)
        isolation.prepare_workspace(isolation_, workspace, slot)
        plan = isolation.user_plan(probe=probe_folder / "probe.py", workspace=workspace,
                                   tmp=tmp, records_fd=records_fd, slot=slot)
    else:
        tmp = workspace / ".tmp"
        tmp.mkdir(exist_ok=True)
        isolation.prepare_workspace(isolation_, workspace, slot)
        # The script runs from its own folder, so the child's sys.path holds the workspace and
        # that folder only, never the grader's modules.
        return subprocess.Popen(
            [sys.executable, str(probe_folder / "probe.py")], cwd=workspace,
            env=isolation.child_environment(isolation_, str(workspace), str(tmp)),
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            start_new_session=True, pass_fds=(records_fd,))
    stdin_read, stdin_write = os.pipe()
    stdout_read, stdout_write = os.pipe()
    launcher = _LAUNCHERS[plan["exec"] is None]
    try:
        pid, status = launcher.fork(plan, stdin_read, stdout_write, records_fd)
    except SandboxFailed:
        os.close(stdin_write)
        os.close(stdout_read)
        raise
    return _ForkedChild(launcher, pid, stdin_write, stdout_read, status)


def run_probes(workspace: Path, probes: list[dict[str, Any]], *, time_limit_s: float,
               memory_limit_mb: int, starters: dict[str, str] | None = None,
               isolation_: Isolation | None = None) -> ChildRun:
    """Run ``probes`` (``{"id", "kind", "args", "seed"}``) in one sandboxed child process in
    ``workspace``, under ``isolation_`` (by default the strongest this machine offers).

    ``starters`` holds the handout's text of the student files: the child builds the given code
    (``train``) from it and stands the starter in for a run_episode.py that does not import.
    """
    isolation_ = isolation_ or default_isolation()
    run = ChildRun(time_limit_s=time_limit_s, memory_limit_mb=memory_limit_mb)
    token = secrets.token_hex(16)
    slot = isolation.SLOTS.take()
    uid = isolation.sandbox_uid(slot) if isolation_.drops_user else None
    namespace = None  # pinned until the sweep is over (isolation.PinnedNamespace)
    process: subprocess.Popen | _ForkedChild | None = None
    try:
        with scratch.temporary_folder(prefix="probe-") as private, \
                tempfile.TemporaryFile(prefix="records-") as records:
            if isolation_.uses_namespaces:
                isolation.prepare_workspace(isolation_, workspace, slot)
            request = {"probes": probes, "memory_limit_mb": memory_limit_mb, "token": token,
                       "file_limit_mb": LIMITS.file_mb,
                       "records_fd": records.fileno(), "starters": starters or {}}
            start = time.monotonic()
            process = _start(isolation_, Path(private), workspace, slot, records.fileno())
            namespace = (isolation.namespace_of_child(process.pid)
                         if isolation_.uses_namespaces else None)
            reader = _CappedReader(process.stdout, OUTPUT_CAP)
            reader.start()
            records_file = os.fstat(records.fileno())
            watchdog = _DiskWatchdog(run, process, workspace, uid,
                                     namespace.name if namespace else None,
                                     shared=isolation_.mode == "user",
                                     excluded={(records_file.st_dev, records_file.st_ino)})
            watchdog.start()
            try:
                process.stdin.write(json.dumps(request).encode("utf-8"))
                process.stdin.close()
            except OSError:  # the child died before reading its request: its status says why
                pass
            try:
                run.returncode = process.wait(timeout=time_limit_s)
            except subprocess.TimeoutExpired:
                run.timed_out = True
            watchdog.done.set()
            watchdog.join()
            # Also after a normal exit: nothing the student's code started may outlive it.
            _kill_group(process)
            if run.timed_out:
                run.returncode = process.wait()
            survivors = isolation.sweep(uid, namespace.name if namespace else None)
            run.seconds = time.monotonic() - start
            reader.join(timeout=5)  # every writer is dead now, so the pipe is at its end
            process.stdout.close()
            run.output = reader.kept.decode("utf-8", errors="replace")
            run.output_bytes = reader.total
            if survivors:
                raise SandboxFailed(f"processes {survivors} of the sandbox would not die")

            records.seek(0)
            data = records.read(RECORDS_CAP + 1)
            capped = len(data) > RECORDS_CAP
            accept_records(data[:RECORDS_CAP].splitlines(), [probe["id"] for probe in probes],
                           token, run)
            if capped and run.rejected is None:
                run.rejected = (f"more than {RECORDS_CAP // (1024 * 1024)} MB of records, the "
                                "most the grader reads from one process")
            if run.returncode == LAUNCH_FAILED and not run.started:  # no student code ran
                raise SandboxFailed(run.output.strip()[-500:] or "the sandbox did not start")
    finally:
        if isinstance(process, _ForkedChild):
            process.release()
        if namespace is not None:
            namespace.close()
        if uid is not None:
            isolation.remove_files_of(uid)
        isolation.SLOTS.give_back(slot)
    return run


_DEFAULT: list[Isolation] = []


def default_isolation() -> Isolation:
    """The strongest isolation this machine offers, chosen once per process."""
    if not _DEFAULT:
        _DEFAULT.append(isolation.choose("auto"))
    return _DEFAULT[0]
