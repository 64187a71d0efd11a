"""Course tooling: which processes the leftover checks of the red-team and isolation tests count.

A check that counts too little lets an escaped process pass; one that counts a process the
other test worker is killing fails at random. These pin both sides on real processes.
"""

import os
import signal
import subprocess
import sys
import time

import pytest

from course.tests import processes

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")


def start(code: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", code])


def live_pids() -> set[int]:
    return set(processes.running_outside_other_workers())


def wait_for(condition, timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, "the process never got there"
        time.sleep(0.02)


def test_a_sleeping_process_counts_as_live():
    child = start("import time; time.sleep(60)")
    try:
        wait_for(lambda: child.pid in live_pids())
    finally:
        child.kill()
        child.wait()


def test_a_zombie_does_not_count_as_live():
    child = start("pass")
    wait_for(lambda: getattr(processes.process_table().get(child.pid), "state", "") == "Z")
    try:
        assert child.pid not in live_pids()
    finally:
        child.wait()


def test_a_process_whose_main_thread_exited_counts_while_another_thread_runs():
    # The main thread's pthread_exit leaves the leader a zombie; the second thread runs on.
    child = start("import ctypes, threading, time\n"
                  "threading.Thread(target=time.sleep, args=(60,)).start()\n"
                  "time.sleep(0.2)\n"
                  "ctypes.CDLL(None).pthread_exit(None)\n")
    try:
        wait_for(lambda: processes.process_table()[child.pid].state == "Z")
        assert child.pid in live_pids()
    finally:
        child.kill()
        child.wait()


def test_a_stopped_process_counts_as_live():
    child = start("import time; time.sleep(60)")
    try:
        wait_for(lambda: child.pid in live_pids())
        os.kill(child.pid, signal.SIGSTOP)
        wait_for(lambda: processes.process_table()[child.pid].state == "T")
        assert child.pid in live_pids()  # SIGCONT would wake it
    finally:
        child.kill()
        child.wait()
