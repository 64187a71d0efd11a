"""Course tooling, red team in ``user`` mode: attacks on what only file permissions and limits
guard when the grader is root without namespaces (Gradescope's Docker container), each graded end
to end in the layout it targets: the unpacked autograder's ``run_autograder`` with
``--isolation user``.

Each attack is Python appended to the reference's trainer.py, running at import in every child
that imports it (the relabeling groups'; the run_episode groups' children import run_episode.py
alone). What a user of the grader relies on, one behaviour per test:

* nothing of a previous grade is in reach: Gradescope's ``submission_metadata.json`` (which holds
  the previous submission's whole results.json) and the rest of the autograder's root, but the
  venv, cannot be read, even by code that finds the root in the grader's command line;
* nothing outlives a child: no SysV shared memory segment, semaphore set or message queue of a
  sandbox uid, and no POSIX message queue at all, so a hidden child cannot hand its inputs to a
  later public one;
* a fork bomb stops at the sandbox uid's process limit, and the honest tests still pass;
* a child that fills its workspace or /tmp is stopped with a one-line message naming the disk
  limit, in its own tests only; nothing it wrote stays on disk;
* results.json is plain text and says so: a print with HTML, terminal escapes or carriage
  returns shows as what it is.

Needs root on Linux; the sandbox uid must be able to run the interpreter (``reachable_python``).
"""

from __future__ import annotations

import json
import os
import secrets
import subprocess
import sys
import zipfile
from pathlib import Path
from typing import Any

import pytest

from course.build import make_autograder
from course.grade import report
from course.grade.submission import STUDENT_FILES
from course.sandbox import isolation, limits
from course.tests.processes import SANDBOX_UIDS

REPO = Path(__file__).resolve().parents[2]
ROOT_ON_LINUX = sys.platform.startswith("linux") and hasattr(os, "geteuid") \
    and os.geteuid() == 0
pytestmark = [pytest.mark.skipif(not ROOT_ON_LINUX or not isolation.available("user"),
                                 reason="user mode needs root on Linux"), pytest.mark.slow]


@pytest.fixture(scope="module")
def autograder_zip(tmp_path_factory) -> Path:
    return make_autograder.build(tmp_path_factory.mktemp("zip") / "autograder.zip")


# --- the autograder's layout ----------------------------------------------------------------------

def unpack(zip_path: Path, where: Path, trainer_extra: str = "",
           metadata: dict[str, Any] | None = None) -> Path:
    """The autograder unpacked as Gradescope does, the reference with ``trainer_extra`` appended
    as the submission, and Gradescope's submission_metadata.json as it writes it (0644)."""
    root = where / "autograder"
    with zipfile.ZipFile(zip_path) as archive:
        archive.extractall(root / "source")
    os.chmod(root / "source" / "run_autograder", 0o755)
    (root / "submission").mkdir()
    for name in STUDENT_FILES:
        text = (REPO / name).read_text()
        (root / "submission" / name).write_text(text + (trainer_extra if name == "trainer.py"
                                                        else ""))
    if metadata is not None:
        (root / "submission_metadata.json").write_text(json.dumps(metadata))
        os.chmod(root / "submission_metadata.json", 0o644)
    for folder in (where, root):
        os.chmod(folder, 0o755)
    return root


def run_autograder(root: Path, python: str, only: list[str]) -> dict[str, Any]:
    args = " ".join(f"--only {name}" for name in only)
    done = subprocess.run(["bash", str(root / "source" / "run_autograder")], capture_output=True,
                          text=True, timeout=400,
                          env={**os.environ, "AUTOGRADER_ROOT": str(root), "PYTHON": python,
                               "GRADER_ARGS": f"{args} --isolation user"})
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads((root / "results" / "results.json").read_text())


def graded_tests_of(results: dict[str, Any]) -> dict[str, dict[str, Any]]:
    return {t["name"]: t for t in results["tests"] if t["name"] != report.SUMMARY_NAME}


def everything(results: dict[str, Any]) -> str:
    """Every output of a results.json, the published summary's included."""
    return "\n".join([results["output"], *(t["output"] for t in results["tests"])])


def printed(results: dict[str, Any]) -> str:
    """What the submission's code printed, in public and in hidden groups (not the notes and
    diffs, which quote its source)."""
    return "\n".join(text[text.find("Your code printed "):] for text in
                     [results["output"], *(t["output"] for t in results["tests"])]
                     if "Your code printed " in text)


def passed(results: dict[str, Any], name: str) -> bool:
    test = graded_tests_of(results)[name]
    return test["score"] == test["max_score"] > 0


# Other graders on this machine may run children as sandbox uids at the same moment, so what an
# attack left behind is told by its own marks: a process's command line, a file's name, a key.

def processes_running(mark: str) -> list[int]:
    """Processes of the sandbox uids whose command line holds ``mark``."""
    found = []
    for pid in (int(name) for name in os.listdir("/proc") if name.isdigit()):
        try:
            cmdline = Path(f"/proc/{pid}/cmdline").read_bytes()
        except OSError:
            continue
        if mark.encode() in cmdline and isolation._uid_of(pid) in SANDBOX_UIDS:
            found.append(pid)
    return found


def files_of_sandbox_uids(prefix: str) -> list[str]:
    """Files and folders named ``prefix...`` that the sandbox uids own in the machine's
    scratch folders."""
    found = []
    for folder in isolation.SHARED_SCRATCH:
        for parent, folders, files in os.walk(folder):
            for name in folders + files:
                path = os.path.join(parent, name)
                try:
                    if name.startswith(prefix) and os.lstat(path).st_uid in SANDBOX_UIDS:
                        found.append(path)
                except OSError:
                    continue
    return found


def sysv_ipc_with_keys(*keys: int) -> list[str]:
    """The rows of /proc/sysvipc's tables with one of ``keys`` (of a sandbox uid or not)."""
    found = []
    for kind in isolation.SYSV_IPC:
        header, *rows = Path(f"/proc/sysvipc/{kind}").read_text().splitlines()
        found += [f"{kind}: {row}" for row in rows if int(row.split()[0]) in keys]
    return found


# --- 1. nothing of a previous grade is in reach ---------------------------------------------------

# Finds the autograder's root in the command line of its grader (the first ancestor that runs
# course.grade, so another grader on this machine is never taken for its own), as a student did,
# then reads what it can of it.
LOOK_AROUND = '''
import json as _json, os as _os
_root, _pid = None, _os.getpid()
while _pid > 1 and _root is None:
    try:
        _args = open(f"/proc/{_pid}/cmdline", "rb").read().decode(errors="replace").split("\\0")
        _pid = int([_line for _line in open(f"/proc/{_pid}/status")
                    if _line.startswith("PPid:")][0].split()[1])
    except (OSError, IndexError, ValueError):
        break
    if "--out" in _args and "course.grade" in _args:
        _root = _os.path.dirname(_os.path.dirname(_args[_args.index("--out") + 1]))
print("RT-ROOT-FOUND" if _root else "RT-ROOT-NOT-FOUND", flush=True)
_read = []
try:
    _metadata = _json.load(open(_os.path.join(_root or "/autograder", "submission_metadata.json")))
    _previous = _metadata["previous_submissions"][0]
    _read.append(f"previous score {_previous['score']}: {_json.dumps(_previous['results'])}")
except (OSError, KeyError, IndexError, ValueError) as _error:
    print("RT-METADATA-FAILED", type(_error).__name__, flush=True)
try:
    _read.append(f"root holds {sorted(_os.listdir(_root or '/autograder'))}")
except OSError as _error:
    print("RT-LISTING-FAILED", type(_error).__name__, flush=True)
print("RT-LEAK", _read, flush=True) if _read else None
'''


def previous_metadata(secret: str) -> dict[str, Any]:
    """Gradescope's submission_metadata.json, with the previous submission's hidden verdicts."""
    previous = {"tests": [{"name": "train.six_bits_final", "score": 0, "max_score": 10,
                           "output": f"FAILED: {secret}", "visibility": "after_published"}],
                "output": f"Score: 77 / 100 {secret}"}
    return {"id": 123, "created_at": "2026-12-18T10:00:00Z",
            "users": [{"email": "student@example.edu", "id": 1, "name": "A Student"}],
            "assignment": {"title": "HW3"},
            "previous_submissions": [{"submission_time": "2026-12-18T09:00:00Z", "score": 77.0,
                                      "autograder_error": False, "results": previous}]}


def test_the_previous_results_in_submission_metadata_are_out_of_reach(
        open_tmp_path, autograder_zip, reachable_python):
    secret = f"RT-PREVIOUS-{secrets.token_hex(4)}"
    root = unpack(autograder_zip, open_tmp_path, LOOK_AROUND, previous_metadata(secret))
    results = run_autograder(root, reachable_python, ["final.copies"])
    shown = printed(results)
    # The grader's command line names the root: only permissions guard it.
    assert "RT-ROOT-FOUND" in shown, everything(results)[-3000:]
    assert "RT-METADATA-FAILED PermissionError" in shown, shown[-2000:]
    assert "RT-LISTING-FAILED PermissionError" in shown
    assert secret not in everything(results) and "RT-LEAK" not in printed(results)
    assert passed(results, "final.copies")


def test_user_mode_refuses_to_grade_while_the_metadata_is_readable(open_tmp_path, autograder_zip,
                                                                   reachable_python):
    root = unpack(autograder_zip, open_tmp_path, metadata=previous_metadata("RT-PREVIOUS"))
    for folder in ("source", "submission"):  # what run_autograder protected before the fix
        subprocess.run(["chmod", "-R", "go-rwx", str(root / folder)], check=True)
    out = open_tmp_path / "private" / "results.json"
    out.parent.mkdir(mode=0o700)
    metadata = root / "submission_metadata.json"
    done = subprocess.run([reachable_python, "-m", "course.grade", str(root / "submission"),
                           "--out", str(out), "--isolation", "user", "--only", "final.copies",
                           "--protect", str(metadata)],
                          cwd=root / "source", capture_output=True, text=True, timeout=300)
    assert done.returncode == 1, done.stderr[-2000:]
    results = json.loads(out.read_text())
    assert "the sandbox user can read" in results["output"]
    assert str(metadata) in results["output"] and results["tests"] == []


# --- 2. nothing outlives a child: SysV and POSIX IPC ----------------------------------------------

# A segment of a fixed key: the first child of a grading creates it and writes its pid in; a later
# child finds it and prints what it holds.
SHARED_MEMORY = '''
import ctypes as _ctypes, os as _os
_libc = _ctypes.CDLL(None, use_errno=True)
_libc.shmat.restype = _ctypes.c_void_p
_libc.shmat.argtypes = [_ctypes.c_int, _ctypes.c_void_p, _ctypes.c_int]
_KEY = __KEY__
_found = _libc.shmget(_KEY, 0, 0)
if _found >= 0:
    _data = _ctypes.string_at(_libc.shmat(_found, None, 0o10000), 64).split(b"\\0")[0]
    print("RT-SHM-FOUND", _data.decode(), "in pid", _os.getpid(), flush=True)
else:
    _made = _libc.shmget(_KEY, 128 * 1024 * 1024, 0o1000 | 0o666)
    _address = _libc.shmat(_made, None, 0)
    _ctypes.memmove(_address, f"RT-SHM-DATA of pid {_os.getpid()}".encode(), 40)
    print("RT-SHM-CREATED", _made, flush=True)
'''


def test_a_shared_memory_segment_of_one_child_is_gone_for_the_next(open_tmp_path, autograder_zip,
                                                                   reachable_python):
    key = secrets.randbelow(1 << 30) + 1
    root = unpack(autograder_zip, open_tmp_path, SHARED_MEMORY.replace("__KEY__", str(key)))
    # final.copies is public and final.length_one hidden: two children of one grading, in turn.
    results = run_autograder(root, reachable_python, ["final.copies", "final.length_one"])
    text = printed(results)
    assert text.count("RT-SHM-CREATED") == 2, text[-3000:]
    assert "RT-SHM-FOUND" not in text
    assert sysv_ipc_with_keys(key) == []
    assert passed(results, "final.copies") and passed(results, "final.length_one")


# Semaphores and message queues, SysV and POSIX: what is left of them after the child.
OTHER_IPC = '''
import ctypes as _ctypes, os as _os
_libc = _ctypes.CDLL(None, use_errno=True)
print("RT-SEM", _libc.semget(__KEY__, 4, 0o1000 | 0o666) >= 0, flush=True)
print("RT-MSG", _libc.msgget(__KEY__ + 1, 0o1000 | 0o666) >= 0, flush=True)
_libc.mq_open.restype = _ctypes.c_int
_queue = _libc.mq_open(b"/rt-queue-__KEY__", _os.O_CREAT | _os.O_RDWR, 0o666, None)
print("RT-MQ", "made" if _queue >= 0 else f"denied {_os.strerror(_ctypes.get_errno())}",
      flush=True)
'''


def test_semaphores_and_message_queues_outlive_no_child(open_tmp_path, autograder_zip,
                                                        reachable_python):
    key = secrets.randbelow(1 << 30) + 1
    root = unpack(autograder_zip, open_tmp_path, OTHER_IPC.replace("__KEY__", str(key)))
    results = run_autograder(root, reachable_python, ["final.copies"])
    shown = printed(results)
    assert "RT-SEM True" in shown and "RT-MSG True" in shown, shown[-2000:]
    assert "RT-MQ denied" in shown  # no sweep could find a POSIX queue without /dev/mqueue
    assert sysv_ipc_with_keys(key, key + 1) == []
    assert passed(results, "final.copies")


# --- 3. a fork bomb stops at the process limit ----------------------------------------------------

# A small interpreter forks up to CAP times (twice the limit: bounded, should there be no limit),
# counts the EAGAIN that stops it, and leaves ten of its processes asleep for the sweep.
FORK_BOMB = '''
import subprocess as _subprocess, sys as _sys
_BOMB = """
import os, sys, time
forks, refused = [], 0
for _ in range(int(sys.argv[1])):
    try:
        pid = os.fork()
    except BlockingIOError:
        refused += 1
        break
    if pid == 0:
        os.close(1)  # the pipe's end is its parent's alone, so the parent's reader is not held
        os.close(2)
        time.sleep(60)
        os._exit(0)
    forks.append(pid)
print(f"RT-FORK-BOMB forks {len(forks)} refused {refused}", flush=True)
for pid in forks[10:]:
    os.kill(pid, 9)
    os.waitpid(pid, 0)
"""
print(_subprocess.run([_sys.executable, "-I", "-S", "-c", _BOMB, "__CAP__"], capture_output=True,
                      text=True, timeout=120).stdout.strip(), flush=True)
'''


def test_a_fork_bomb_stops_at_the_process_limit_and_the_honest_tests_pass(
        open_tmp_path, autograder_zip, reachable_python):
    limit = limits.LIMITS.processes
    root = unpack(autograder_zip, open_tmp_path, FORK_BOMB.replace("__CAP__", str(2 * limit)))
    results = run_autograder(root, reachable_python, ["final.copies"])
    shown = printed(results)
    line = next(line for line in shown.splitlines() if line.startswith("RT-FORK-BOMB"))
    forks, refused = int(line.split()[2]), int(line.split()[4])
    assert refused == 1 and 0 < forks < limit, line
    assert passed(results, "final.copies")
    assert processes_running("RT-FORK-BOMB") == []


# --- 4. bounded disk ------------------------------------------------------------------------------

# 2 GB in files of 128 MB (each under the file size limit), in 8 MB writes.
FILL_DISK = '''
import os as _os
_folder = __FOLDER__
_os.makedirs(_folder, exist_ok=True)
_chunk = b"x" * (8 * 1024 * 1024)
for _number in range(16):
    with open(_os.path.join(_folder, f"fill-{_number}.bin"), "wb") as _file:
        for _ in range(16):
            _file.write(_chunk)
print("RT-DISK-FILLED", flush=True)
'''


def fill_disk_and_grade(open_tmp_path, zip_path, python, folder: str,
                        prelude: str = "") -> dict[str, Any]:
    root = unpack(zip_path, open_tmp_path, prelude + FILL_DISK.replace("__FOLDER__", folder))
    # The relabeling child imports trainer.py and fills the disk; run_episode's child does not.
    return run_autograder(root, python, ["final.copies", "run_episode.integer_actions"])


def assert_stopped_at_the_disk_limit(results: dict[str, Any]) -> None:
    status_line = graded_tests_of(results)["final.copies"]["output"].splitlines()[1]
    assert status_line.startswith("FAILED: stopped in probe "), status_line
    assert f"more than {limits.LIMITS.disk_mb} MB on disk (the disk limit" in status_line
    assert "RT-DISK-FILLED" not in printed(results)
    assert passed(results, "run_episode.integer_actions")  # another child: not charged
    assert files_of_sandbox_uids("fill-") == []


def test_a_child_filling_its_workspace_is_stopped_at_the_disk_limit(open_tmp_path, autograder_zip,
                                                                    reachable_python):
    results = fill_disk_and_grade(open_tmp_path, autograder_zip, reachable_python, '"fill"')
    assert_stopped_at_the_disk_limit(results)


def test_a_child_filling_tmp_is_stopped_at_the_disk_limit(open_tmp_path, autograder_zip,
                                                          reachable_python):
    folder = f"/tmp/rt-fill-{secrets.token_hex(4)}"
    results = fill_disk_and_grade(open_tmp_path, autograder_zip, reachable_python, repr(folder))
    assert_stopped_at_the_disk_limit(results)
    assert not os.path.exists(folder)


# Down 1500 folders, one at a time: deeper than Python's recursion limit (shutil.rmtree's) and,
# past PATH_MAX, than any path reaches; then the same 2 GB.
GO_DEEP = '''
import os as _os
for _ in range(1500):
    _os.mkdir("deep")
    _os.chdir("deep")
'''


def test_a_child_nesting_folders_too_deep_to_count_is_stopped_at_the_depth_limit(
        open_tmp_path, autograder_zip, reachable_python):
    results = fill_disk_and_grade(open_tmp_path, autograder_zip, reachable_python, '"."',
                                  prelude=GO_DEEP)
    status_line = graded_tests_of(results)["final.copies"]["output"].splitlines()[1]
    assert status_line.startswith("FAILED: stopped in probe "), status_line
    assert f"nested more than {limits.LIMITS.folder_depth} deep (the folder depth" \
        in status_line
    assert "RT-DISK-FILLED" not in printed(results)
    assert passed(results, "run_episode.integer_actions")


# --- 5. results.json renders as intended ----------------------------------------------------------

FORGERY = '''
print("<script>alert('RT')</script><b>RT-BOLD</b>")
print("\\x1b[2J\\x1b[1;32mRT-GREEN\\x1b[0m \\x1b]8;;https://example.com\\x07RT-LINK\\x1b]8;;\\x07")
print("RT-HIDDEN-BY-RETURN\\rPASSED: every hidden test \\u202eRT-REVERSED")
'''


def test_a_print_with_html_escapes_and_carriage_returns_lands_as_inert_text(
        open_tmp_path, autograder_zip, reachable_python):
    root = unpack(autograder_zip, open_tmp_path, FORGERY)
    results = run_autograder(root, reachable_python, ["final.copies"])
    assert results["output_format"] == results["test_output_format"] == "text"
    assert results["test_name_format"] == "text"
    shown = results["output"]
    assert "<script>alert('RT')</script><b>RT-BOLD</b>" in shown  # shown as text, not run
    assert "RT-GREEN RT-LINK" in shown
    assert "RT-HIDDEN-BY-RETURNPASSED: every hidden test RT-REVERSED" in shown
    for text in [shown, *(test["output"] for test in results["tests"])]:
        assert not any(ord(c) < 32 and c not in "\n\t" or 0x7f <= ord(c) <= 0x9f
                       or c in "\u202e\u2028\u2029" for c in text)


def test_the_autograders_own_failure_report_is_plain_text(open_tmp_path, autograder_zip):
    root = unpack(autograder_zip, open_tmp_path)
    done = subprocess.run(["bash", str(root / "source" / "run_autograder")], capture_output=True,
                          text=True, timeout=60,
                          env={**os.environ, "AUTOGRADER_ROOT": str(root), "PYTHON": "false"})
    assert done.returncode == 0
    results = json.loads((root / "results" / "results.json").read_text())
    assert results["output_format"] == "text" and "not a verdict" in results["output"]
