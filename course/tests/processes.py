"""The machine's processes, as the tests that look for what a grading left running see them.

``python -m pytest`` runs two test files at once (see conftest.py), so while one test checks that
no sandbox uid has a process left, a test of the other worker may be grading, with children of
sandbox uids of its own. Those descend from that other worker. What a grading leaves behind
does not: an escaped process is reparented to init, or to a subreaper of its own grader, never
into another worker's tree. So the checks count every process but the other workers'.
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


def process_table() -> dict[int, Proc]:
    """pid -> the process, for every process this one can see."""
    table = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            status = Path(f"/proc/{entry}/status").read_text()
            cmdline = Path(f"/proc/{entry}/cmdline").read_bytes()
        except OSError:
            continue
        fields = dict(line.split(":", 1) for line in status.splitlines() if ":" in line)
        table[int(entry)] = Proc(int(fields["PPid"]), int(fields["Uid"].split()[0]),
                                 fields["Name"].strip(), fields["State"].split()[0],
                                 cmdline.replace(b"\0", b" ").decode(errors="replace"))
    return table


def other_test_workers(table: dict[int, Proc]) -> set[int]:
    """The pids of the other pytest-xdist workers (the controller's other children); none when
    the tests run in one process."""
    if not os.environ.get("PYTEST_XDIST_WORKER"):
        return set()
    controller = os.getppid()
    return {pid for pid, proc in table.items() if proc.ppid == controller and pid != os.getpid()}


def running_outside_other_workers() -> dict[int, Proc]:
    """Every live process (zombies are dead, only not yet reaped) that descends from no other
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
            if proc.state != "Z" and not of_another_worker(pid)}


def of_sandbox_uids() -> list[int]:
    """The pids of the sandbox uids' live processes that no other test worker runs."""
    return [pid for pid, proc in running_outside_other_workers().items()
            if proc.uid in SANDBOX_UIDS]
