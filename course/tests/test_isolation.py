"""Course tooling: each isolation setting of the grader, its limits and its deadline.

The attacks themselves are in ``test_red_team.py``; these tests check that each setting the
README's table names does what it says where it can be had here (as root: all of them), that a
grader never shares a sandbox uid with another grader, and that the limits of Gradescope's
smallest machine (768 MB, half a CPU) reach the messages and the deadline.
"""

import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from course import isolation, make_autograder
from course.grade import grade_submission
from course.markers import make_starter
from course.submission import STUDENT_FILES

REPO = Path(__file__).resolve().parents[2]
ROOT_ON_LINUX = sys.platform.startswith("linux") and os.geteuid() == 0
pytestmark = [pytest.mark.skipif(not ROOT_ON_LINUX, reason="the sandboxes need root on Linux"),
              pytest.mark.slow]

# Appended to the reference's trainer.py: prints what the child can see, for the report.
SEE = '''
import os as _os
print("SEE uid", _os.getuid(), "processes", len([p for p in _os.listdir("/proc") if p.isdigit()]))
print("SEE grader", _os.path.exists(GRADER_ROOT + "/course/points.json"))
print("SEE caps", [l.split()[1] for l in open("/proc/self/status") if l.startswith("CapEff")][0])
import socket as _socket
try:
    _socket.create_connection(("127.0.0.1", 9), timeout=2)
    print("SEE net reached")
except PermissionError:
    print("SEE net denied")
except OSError as _error:
    print("SEE net unreachable", type(_error).__name__)
'''


def submission(folder: Path, trainer_extra: str = "", episode_extra: str = "",
               starter: bool = False, grader_root: Path = REPO) -> Path:
    """The reference (or the starter) with code appended; GRADER_ROOT names ``grader_root``."""
    folder.mkdir(parents=True, exist_ok=True)
    for name, extra in zip(STUDENT_FILES, (trainer_extra, episode_extra), strict=True):
        text = (REPO / name).read_text()
        if starter:
            text = make_starter(text, name)
        (folder / name).write_text(text + extra.replace("GRADER_ROOT", repr(str(grader_root))))
    return folder


def printed(grading) -> str:
    return "\n".join(grading.code_output + grading.hidden_code_output)


@pytest.mark.parametrize("mode", ["namespaces", "user-namespaces"])
def test_a_namespace_sandbox_hides_the_grader_and_has_no_capabilities(tmp_path, mode):
    if not isolation.available(mode):
        pytest.skip(f"{mode} is not available on this machine")
    grading = grade_submission(submission(tmp_path / "s", SEE), only=["final.copies"],
                               isolation_=mode)
    assert grading.score == grading.max_score > 0
    seen = printed(grading)
    assert "SEE grader False" in seen
    assert "processes 1" in seen  # its own PID namespace: the probe alone
    assert "SEE caps 0000000000000000" in seen
    assert "SEE net unreachable" in seen  # a network namespace of its own, with no interface up
    uid = int(seen.split("SEE uid ")[1].split()[0])
    if mode == "namespaces":
        assert isolation.SANDBOX_UID <= uid < isolation.SANDBOX_UID + isolation.MAX_SLOTS
    else:  # root of its own user namespace, which is the grader's uid outside it
        assert uid == 0


def test_user_mode_refuses_while_the_sandbox_user_could_read_the_grader(tmp_path):
    # /work's checkout is readable by every user: without namespaces nothing would hide it.
    with pytest.raises(isolation.IsolationUnavailable):
        grade_submission(submission(tmp_path / "s"), only=["final.copies"], isolation_="user")


def test_user_mode_grades_in_the_autograder_layout_as_a_sandbox_user(tmp_path):
    """As on Gradescope without namespaces: run_autograder makes the grader root's alone."""
    python_folders = [Path(p) for p in isolation.python_folders()]
    # This machine's Python may sit under /root (0700): let other users pass through to it.
    opened = [p for p in (Path("/root"),) if any(str(f).startswith("/root/") for f in
                                                 python_folders)]
    modes = {p: p.stat().st_mode & 0o7777 for p in opened}
    root = tmp_path / "autograder"
    zip_path = make_autograder.build(tmp_path / "autograder.zip")
    with zipfile.ZipFile(zip_path) as archive:
        archive.extractall(root / "source")
    os.chmod(root / "source" / "run_autograder", 0o755)
    submission(root / "submission", SEE, grader_root=root / "source")
    for folder in (tmp_path, root):
        os.chmod(folder, 0o755)
    try:
        for path in opened:
            os.chmod(path, modes[path] | 0o011)
        done = subprocess.run(
            ["bash", str(root / "source" / "run_autograder")], capture_output=True, text=True,
            timeout=300, env={**os.environ, "AUTOGRADER_ROOT": str(root), "PYTHON": sys.executable,
                              "GRADER_ARGS": "--only final.copies --isolation user"})
    finally:
        for path, mode in modes.items():
            os.chmod(path, mode)
    results = json.loads((root / "results" / "results.json").read_text())
    assert done.returncode == 0, done.stderr
    tests = {test["name"]: test for test in results["tests"]}
    assert tests["final.copies"]["score"] == 2, results
    uid = int(results["output"].split("SEE uid ")[1].split()[0])
    assert isolation.SANDBOX_UID <= uid < isolation.SANDBOX_UID + isolation.MAX_SLOTS
    assert "SEE grader False" in results["output"]
    assert "SEE net denied" in results["output"]  # no network namespace: a seccomp filter


def test_no_isolation_is_named_in_the_report(tmp_path):
    grading = grade_submission(submission(tmp_path / "s"), only=["final.copies"],
                               isolation_="none")
    assert any(note.startswith("WARNING: NOT ISOLATED") for note in grading.notes)


def test_two_graders_never_hold_the_same_sandbox_slot():
    held = isolation.SLOTS.take()
    try:
        other = subprocess.run(
            [sys.executable, "-c", "from course import isolation; print(isolation.SLOTS.take())"],
            cwd=REPO, capture_output=True, text=True, timeout=60)
        assert int(other.stdout) != held
    finally:
        isolation.SLOTS.give_back(held)


def new_namespace_name() -> str:
    return subprocess.run(["unshare", "--fork", "--pid", "--mount-proc", "readlink",
                           "/proc/self/ns/pid"], capture_output=True, text=True,
                          check=True, timeout=30).stdout.strip()


def test_a_finished_childs_namespace_keeps_its_number_until_its_sweep_is_done():
    # The kernel gives a freed namespace's number to the next new one: a sweep by that number
    # would kill another child, as it did to whole strategies of concurrently graded submissions.
    child = subprocess.Popen(["unshare", "--fork", "--pid", "--mount-proc", "sleep", "1"])
    pinned = isolation.namespace_of_child(child.pid)
    try:
        assert pinned is not None and pinned.name.startswith("pid:[")
        child.wait(timeout=30)
        assert pinned.name not in {new_namespace_name() for _ in range(30)}
    finally:
        if pinned is not None:
            pinned.close()
        child.kill()
        child.wait()


def test_a_memory_hog_is_told_the_container_limit_that_applied(tmp_path):
    from course.gradescope_limits import run_limited

    hog = "\n_hog = [bytearray(50 * 1024 * 1024) for _ in range(100)]\n"
    folder = submission(tmp_path / "s", hog)
    out = tmp_path / "results.json"
    measured = run_limited([sys.executable, "-m", "course.grade", str(folder), "--only",
                            "final.copies", "--out", str(out)], memory_mb=768, cpus=1.0,
                           timeout_s=300, cwd=REPO)
    assert measured.returncode == 0 and not measured.timed_out
    message = json.loads(out.read_text())["tests"][0]["output"]
    assert "768 MB" in message and "4096" not in message


def test_the_total_deadline_leaves_time_for_the_report(tmp_path):
    hang = "\nwhile True:\n    pass\n"
    folder = submission(tmp_path / "s", hang, starter=True)
    grading = grade_submission(folder, only=["final.*", "future.*"], jobs=1, deadline_s=75)
    assert grading.seconds < 45
    messages = [test.message for test in grading.tests]
    assert any("timed out" in message for message in messages)
    assert any(message.startswith("not run: the grader's total time (75 s)")
               for message in messages)
    assert grading.score == 0


def test_sandbox_users_have_no_process_left_after_grading(tmp_path):
    daemon = ("\nimport os as _os, time as _time\n"
              "if _os.fork() == 0:\n"
              "    _os.setsid()\n"
              "    _time.sleep(120)\n")
    grade_submission(submission(tmp_path / "s", daemon), only=["final.copies"])
    uids = range(isolation.SANDBOX_UID, isolation.SANDBOX_UID + isolation.MAX_SLOTS)
    left = [pid for pid in os.listdir("/proc") if pid.isdigit()
            and isolation._uid_of(int(pid)) in uids]
    assert left == []
