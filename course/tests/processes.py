"""The machine's processes, as the tests that look for what a grading left running see them.

``python -m pytest`` runs two test files at once (see conftest.py), so while one test checks that
no sandbox uid has a process left, a test of the other worker may be grading, with children of
sandbox uids of its own. Those descend from that other worker. What a grading leaves behind
does not: an escaped process is reparented to init, or to a subreaper of its own grader, never
into another worker's tree. So the checks count every process but the other workers'.

The table is read one process at a time, and the other worker's sweep kills its children while
it is read: a child whose launcher died a moment before is already reparented to init. Such a
child is doomed (SIGKILL pending, or exiting), and the kernel delivers that signal before it can
run again, so it is no survivor. A process counts as live while any of its threads could still
run code: a main thread that called ``pthread_exit`` reads as a zombie while its other threads
run on.
"""

import os
from dataclasses import dataclass
from pathlib import Path

from course.sandbox import isolation

SANDBOX_UIDS = range(isolation.SANDBOX_UID, isolation.SANDBOX_UID + isolation.MAX_SLOTS)


@dataclass
class Proc:
    ppid: int
    uid: int
    name: str
    state: str  # "R", "S", "Z", ... as in /proc/PID/status
    cmdline: str
    doomed: bool  # no thread of it can run code again (see the module's docstring)


PF_EXITING = 0x4  # include/linux/sched.h: the task is in do_exit
SIGKILL_BIT = 1 << (9 - 1)  # SIGKILL in a /proc signal mask


def _status_fields(text: str) -> dict[str, str]:
    """``/proc/.../status`` as a dict: ``"PPid" -> "\t1"``, ..."""
    return dict(line.split(":", 1) for line in text.splitlines() if ":" in line)


def _thread_is_doomed(task: Path) -> bool:
    stat = (task / "stat").read_text()
    after_name = stat[stat.rindex(")") + 2:].split()  # the name itself may hold ") "
    state, flags = after_name[0], int(after_name[6])
    status = _status_fields((task / "status").read_text())
    pending = int(status["SigPnd"], 16) | int(status["ShdPnd"], 16)
    return state in "ZXx" or bool(flags & PF_EXITING) or bool(pending & SIGKILL_BIT)


def _is_doomed(pid: str) -> bool:
    tasks = Path(f"/proc/{pid}/task")
    for task in tasks.iterdir():
        try:
            if not _thread_is_doomed(task):
                return False
        except (OSError, ValueError, KeyError):
            continue  # that thread is gone
    return True


def process_table() -> dict[int, Proc]:
    """pid -> the process, for every process this one can see."""
    table = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            status = Path(f"/proc/{entry}/status").read_text()
            cmdline = Path(f"/proc/{entry}/cmdline").read_bytes()
            doomed = _is_doomed(entry)
        except OSError:
            continue
        fields = _status_fields(status)
        table[int(entry)] = Proc(int(fields["PPid"]), int(fields["Uid"].split()[0]),
                                 fields["Name"].strip(), fields["State"].split()[0],
                                 cmdline.replace(b"\0", b" ").decode(errors="replace"), doomed)
    return table


def other_test_workers(table: dict[int, Proc]) -> set[int]:
    """The pids of the other pytest-xdist workers (the controller's other children); none when
    the tests run in one process."""
    if not os.environ.get("PYTEST_XDIST_WORKER"):
        return set()
    controller = os.getppid()
    return {pid for pid, proc in table.items() if proc.ppid == controller and pid != os.getpid()}


def running_outside_other_workers() -> dict[int, Proc]:
    """Every live process (not doomed: see the module's docstring) that descends from no other
    test worker."""
    table = process_table()
    others = other_test_workers(table)

    def of_another_worker(pid: int) -> bool:
        seen = set()
        while pid in table and pid not in seen and pid > 1:
            if pid in others:
                return True
            seen.add(pid)
            pid = table[pid].ppid
        return False

    return {pid: proc for pid, proc in table.items()
            if not proc.doomed and not of_another_worker(pid)}


def of_sandbox_uids() -> list[int]:
    """The pids of the sandbox uids' live processes that no other test worker runs."""
    return [pid for pid, proc in running_outside_other_workers().items()
            if proc.uid in SANDBOX_UIDS]
