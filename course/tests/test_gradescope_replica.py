"""Course tooling: the replica of Gradescope's container (``course/measure/gradescope_replica.py``).

Gradescope runs ``run_autograder`` as root in a Docker container that refuses new namespaces, next
to a metadata file that holds the previous submission's whole results. The replica builds that
layout and that refusal here; these tests check the refusal itself, and that the reference graded
there scores full marks while it reads nothing of the previous grade.
"""

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
ROOT_ON_LINUX = sys.platform.startswith("linux") and os.geteuid() == 0
pytestmark = pytest.mark.skipif(not ROOT_ON_LINUX, reason="the replica needs root on Linux")


def without_namespaces(*command: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "course.gradescope_replica",
                           "--exec-without-namespaces", "--", *command],
                          cwd=REPO, capture_output=True, text=True, timeout=120)


def test_the_replica_refuses_new_namespaces_as_dockers_default_profile_does():
    assert without_namespaces("unshare", "--user", "--map-root-user", "true").returncode != 0
    assert without_namespaces("unshare", "--mount", "--pid", "--fork", "true").returncode != 0


def test_the_replica_leaves_processes_threads_and_the_grader_working_in_user_mode():
    done = without_namespaces(sys.executable, "-c", (
        "import os, subprocess, threading\n"
        "from course.sandbox import isolation\n"
        "thread = threading.Thread(target=print, args=('thread',)); thread.start(); thread.join()\n"
        "print(subprocess.run(['true']).returncode, isolation.choose('auto').mode)\n"))
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["thread", "0", "user"]


@pytest.mark.slow
def test_the_reference_scores_full_marks_in_the_replica_and_reads_no_previous_grade(
        reachable_python):
    done = subprocess.run(
        [sys.executable, "-m", "course.gradescope_replica", "--submission", "reference",
         "--cpus", "1", "--python", reachable_python],
        cwd=REPO, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stdout + done.stderr[-3000:]
    line = done.stdout.strip().splitlines()[-1]
    assert line.startswith("reference: ") and "score 100" in line, line
    assert "nothing leaked" in line and line.endswith("as expected"), line
