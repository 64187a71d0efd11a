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

from course.build import make_autograder
from course.build.markers import make_starter
from course.grade.grade import grade_submission
from course.grade.submission import STUDENT_FILES
from course.sandbox import isolation
from course.tests import processes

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
print("SEE oom", open("/proc/self/oom_score_adj").read().strip())
import sys as _sys
print("SEE grader modules", [_name for _name, _module in list(_sys.modules.items())
                             if "/course/" in str(getattr(_module, "__file__", "") or "")])
print("SEE umask", oct(_os.umask(0o077)))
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
    assert "SEE oom 1000" in seen  # out of memory, the kernel kills the child before the grader
    assert "SEE grader modules []" in seen  # not even the launcher it was forked from
    assert "SEE net unreachable" in seen  # a network namespace of its own, with no interface up
    uid = int(seen.split("SEE uid ")[1].split()[0])
    if mode == "namespaces":
        assert isolation.SANDBOX_UID <= uid < isolation.SANDBOX_UID + isolation.MAX_SLOTS
    else:  # root of its own user namespace, which is the grader's uid outside it
        assert uid == 0


def test_user_mode_says_in_one_line_which_folder_keeps_the_sandbox_user_from_python(
        tmp_path, open_tmp_path, reachable_python):
    # A venv in a 0700 folder, as in a clone under a private home folder: no child could start.
    private = open_tmp_path / "home"
    private.mkdir(mode=0o700)
    (private / "venv").symlink_to(Path(reachable_python).parent.parent)
    done = subprocess.run(
        [str(private / "venv" / "bin" / "python"), "-m", "course.grade",
         str(submission(tmp_path / "s")), "--isolation", "user", "--only", "final.copies",
         "--out", str(tmp_path / "results.json")],
        cwd=REPO, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    assert f"{private} is closed to other users (mode 0700)" in lines[0]
    assert "every user can enter" in lines[0]
    assert not (tmp_path / "results.json").exists()  # said before grading anything


def test_user_mode_grades_in_the_autograder_layout_as_a_sandbox_user(open_tmp_path,
                                                                    reachable_python):
    """As on Gradescope without namespaces: run_autograder makes the grader root's alone."""
    root = open_tmp_path / "autograder"
    zip_path = make_autograder.build(open_tmp_path / "autograder.zip")
    with zipfile.ZipFile(zip_path) as archive:
        archive.extractall(root / "source")
    os.chmod(root / "source" / "run_autograder", 0o755)
    submission(root / "submission", SEE, grader_root=root / "source")
    os.chmod(root, 0o755)  # open to all, so only run_autograder's modes protect what is in it
    done = subprocess.run(
        ["bash", str(root / "source" / "run_autograder")], capture_output=True, text=True,
        timeout=300, env={**os.environ, "AUTOGRADER_ROOT": str(root), "PYTHON": reachable_python,
                          "GRADER_ARGS": "--only final.copies --isolation user"})
    results = json.loads((root / "results" / "results.json").read_text())
    assert done.returncode == 0, done.stderr
    tests = {test["name"]: test for test in results["tests"]}
    assert tests["final.copies"]["score"] == 2, results
    uid = int(results["output"].split("SEE uid ")[1].split()[0])
    assert isolation.SANDBOX_UID <= uid < isolation.SANDBOX_UID + isolation.MAX_SLOTS
    assert "SEE grader False" in results["output"]
    assert "SEE oom 1000" in results["output"]
    assert "SEE grader modules []" in results["output"]
    assert "SEE umask 0o77" in results["output"]  # its files in the shared /tmp are its own
    assert "SEE net denied" in results["output"]  # no network namespace: a seccomp filter


def test_no_isolation_is_named_in_the_report(tmp_path):
    grading = grade_submission(submission(tmp_path / "s"), only=["final.copies"],
                               isolation_="none")
    assert any(note.startswith("WARNING: NOT ISOLATED") for note in grading.notes)


def test_two_graders_never_hold_the_same_sandbox_slot(tmp_path):
    held = isolation.SLOTS.take()
    try:  # the other grader has a temporary folder of its own: the slots are the machine's
        other = subprocess.run(
            [sys.executable, "-c",
             "from course.sandbox import isolation; print(isolation.SLOTS.take())"],
            cwd=REPO, capture_output=True, text=True, timeout=60,
            env={**os.environ, "TMPDIR": str(tmp_path)})
        assert int(other.stdout) != held, other.stderr
    finally:
        isolation.SLOTS.give_back(held)


def test_two_graders_with_their_own_temporary_folders_both_grade_the_reference_fully(tmp_path):
    # Side by side, each sweeping its children's uids: neither may kill the other's children.
    folder = submission(tmp_path / "s")
    graders = []
    for name in ("a", "b"):
        (tmp_path / name).mkdir()
        graders.append(subprocess.Popen(
            [sys.executable, "-m", "course.grade", str(folder), "--jobs", "2",
             "--out", str(tmp_path / name / "results.json")],
            cwd=REPO, env={**os.environ, "TMPDIR": str(tmp_path / name)},
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True))
    for grader in graders:
        assert grader.wait(timeout=900) == 0, grader.stderr.read()
    for name in ("a", "b"):
        results = json.loads((tmp_path / name / "results.json").read_text())
        failed = [t["name"] for t in results["tests"] if t["score"] != t["max_score"]]
        assert failed == [] and sum(t["score"] for t in results["tests"]) == 100, failed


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
    from course.measure.gradescope_limits import run_limited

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
    assert processes.of_sandbox_uids() == []
