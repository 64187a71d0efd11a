"""Where student code runs: what isolates each child process from the grader, and how it is swept.

Every child runs in the strongest setting this machine offers (``choose``):

- ``namespaces`` (the grader is root and may make namespaces, e.g. a CI machine or a staff
  server): fresh mount, PID, network, IPC and UTS namespaces, a root folder that holds only the
  system folders, the Python installation, the probe and the workspace (``launcher.py``), and a
  dedicated unprivileged user per child slot. No network, no view of the grader's files, of the
  export folder, of other workspaces or of the results; when the child's first process ends, the
  kernel kills every process left in its PID namespace.
- ``user-namespaces`` (not root, e.g. a TA's laptop): the same view and namespaces inside an
  unprivileged user namespace; the child keeps the grader's uid but loses every capability.
- ``user`` (root without namespaces, as in a Docker container such as Gradescope's): a dedicated
  unprivileged user per child slot, a private 0700 workspace and tmp, and a seccomp filter that
  lets it open no socket but a local (AF_UNIX) one, so no network. Nothing hides the rest of
  the disk, so before the first child the grader checks, as that user, that the files it must
  protect (its own tree, the submission, the results, every ``--protect`` path: in the
  autograder, all of its root but the venv) cannot be read, and refuses otherwise. Nothing
  private holds its IPC objects or scratch files either: they are removed after each child.
- ``none``: only on request (``--isolation none``), with a warning in the report.

The sandbox users are plain uids with no account (``SANDBOX_UID + slot``): nothing is added to
``/etc/passwd`` and nothing needs removing. After each child, every process of its PID namespace
and of its uid is killed before the grader reads any result or file (``sweep``).
"""

from __future__ import annotations

import errno
import fcntl
import os
import shutil
import signal
import site
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from course.sandbox.limits import LIMITS
from course.sandbox.scratch import remove_tree

MODES = ("namespaces", "user-namespaces", "user", "none")
SANDBOX_UID = 64_500  # uids SANDBOX_UID .. SANDBOX_UID + MAX_SLOTS - 1; their gids are the same
MAX_SLOTS = 64
UNSHARE = ("--mount", "--pid", "--net", "--ipc", "--uts")
LAUNCHER = Path(__file__).resolve().parent / "launcher.py"
# Variables of the grader's environment that the child may see (the rest may be secrets).
PASSED_VARIABLES = ("LANG", "LC_ALL", "MUJOCO_GL", "PYOPENGL_PLATFORM", "OPENBLAS_CORETYPE",
                    "OPENBLAS_L2_SIZE")


class IsolationUnavailable(Exception):
    """The requested (or any) isolation cannot be had here; the message says what to do."""


@dataclass(frozen=True)
class Isolation:
    mode: str

    @property
    def isolated(self) -> bool:
        return self.mode != "none"

    @property
    def uses_namespaces(self) -> bool:
        return self.mode in ("namespaces", "user-namespaces")

    @property
    def drops_user(self) -> bool:
        return self.mode in ("namespaces", "user")

    def describe(self) -> str:
        return {
            "namespaces": "namespaces and a sandbox user: no network, no view of the grader",
            "user-namespaces": "an unprivileged user namespace: no network, no view of the "
                               "grader",
            "user": "a sandbox user, a private workspace and no network sockets (no "
                    "namespaces on this machine)",
            "none": "NOT ISOLATED: the submission's code ran as the grader's user, with its "
                    "files and the network in reach",
        }[self.mode]


def _unshare_works(extra: tuple[str, ...]) -> bool:
    unshare = shutil.which("unshare")
    if unshare is None:
        return False
    try:
        return subprocess.run([unshare, *extra, *UNSHARE, "true"], capture_output=True,
                              timeout=30).returncode == 0
    except (OSError, subprocess.SubprocessError):
        return False


def available(mode: str) -> bool:
    is_root = hasattr(os, "geteuid") and os.geteuid() == 0
    if mode == "namespaces":
        return is_root and sys.platform.startswith("linux") and _unshare_works(())
    if mode == "user-namespaces":
        return sys.platform.startswith("linux") and _unshare_works(("--user", "--map-root-user"))
    if mode == "user":
        return is_root and sys.platform.startswith("linux")
    return mode == "none"


def choose(requested: str = "auto") -> Isolation:
    """The isolation to grade with: ``requested``, or with ``auto`` the strongest available."""
    if requested == "auto":
        for mode in ("namespaces", "user-namespaces", "user"):
            if available(mode):
                return Isolation(mode)
        raise IsolationUnavailable(
            "no isolation for student code is available here (not root, and unprivileged user "
            "namespaces are disabled): grade as root, or enable user namespaces "
            "(sysctl kernel.unprivileged_userns_clone=1), or pass --isolation none to grade "
            "unisolated, at your own risk")
    if requested not in MODES:
        raise IsolationUnavailable(f"unknown isolation {requested!r}; choose from {MODES}")
    if not available(requested):
        raise IsolationUnavailable(f"isolation {requested!r} is not available on this machine")
    return Isolation(requested)


def container_memory_mb() -> int | None:
    """The memory limit of this process's cgroup (a container's, e.g. Gradescope's 768 MB), in
    MB, or None when there is none."""
    try:
        lines = Path("/proc/self/cgroup").read_text().splitlines()
    except OSError:
        return None
    limits = []
    for line in lines:
        _, controllers, path = line.split(":", 2)
        if controllers == "":  # cgroup v2
            candidates = [Path("/sys/fs/cgroup") / path.lstrip("/") / "memory.max"]
        elif "memory" in controllers.split(","):
            candidates = [Path("/sys/fs/cgroup/memory") / path.lstrip("/") /
                          "memory.limit_in_bytes",
                          Path("/sys/fs/cgroup/memory/memory.limit_in_bytes")]
        else:
            continue
        for candidate in candidates:
            try:
                text = candidate.read_text().strip()
            except OSError:
                continue
            if text.isdigit() and int(text) < 1 << 50:  # "max" or a huge number: no limit
                limits.append(int(text) // (1024 * 1024))
            break
    return min(limits) if limits else None


# --- the sandbox users ---------------------------------------------------------------------------

class Slots:
    """Hands out child slots, so sandbox uids, to the children that run at once, also across
    grading processes: a slot is held by an exclusive lock on a file of its own (in a folder
    only root can enter), so two graders on one machine never share a uid, and one grader's
    sweep never kills the other's child."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self._held: dict[int, int] = {}  # slot -> descriptor of its locked file

    def take(self) -> int:
        self.folder.mkdir(mode=0o700, parents=True, exist_ok=True)
        found = os.lstat(self.folder)
        if found.st_uid != os.geteuid() or found.st_mode & 0o077 or os.path.islink(self.folder):
            raise IsolationUnavailable(f"{self.folder} is not this user's private folder; "
                                       "remove it and grade again")
        while True:
            for slot in range(MAX_SLOTS):
                fd = os.open(self.folder / f"slot-{slot}.lock", os.O_RDWR | os.O_CREAT, 0o600)
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except BlockingIOError:
                    os.close(fd)
                    continue
                self._held[slot] = fd
                return slot
            time.sleep(0.1)

    def give_back(self, slot: int) -> None:
        fd = self._held.pop(slot)
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)


def slots_folder() -> Path:
    """The one folder of slot locks on this machine, whatever ``TMPDIR`` says: two graders with
    different temporary folders must still see each other's locks, or they would share a uid and
    each one's sweep would kill the other's child."""
    if os.geteuid() == 0 and os.path.isdir("/run"):
        return Path("/run/course-grader-slots")
    return Path(f"/tmp/course-grader-slots-{os.geteuid()}")  # no sandbox uids without root


def sweep_free_slots() -> None:
    """Kill every process of a sandbox uid whose slot no grader holds: what the children of a
    grading process that was killed still run (a held slot is a live grader's, and left alone).
    Only root can; elsewhere this does nothing."""
    if not hasattr(os, "geteuid") or os.geteuid() != 0 or not SLOTS.folder.is_dir():
        return
    for slot in range(MAX_SLOTS):
        fd = os.open(SLOTS.folder / f"slot-{slot}.lock", os.O_RDWR | os.O_CREAT, 0o600)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            continue
        try:
            sweep(sandbox_uid(slot), None)
        finally:
            fcntl.flock(fd, fcntl.LOCK_UN)
            os.close(fd)


SLOTS = Slots(slots_folder())


def sandbox_uid(slot: int) -> int:
    return SANDBOX_UID + slot


def prepare_workspace(isolation: Isolation, workspace: Path, slot: int) -> None:
    """The workspace and everything in it belong to the slot's user, and to no one else."""
    if isolation.drops_user:
        uid = sandbox_uid(slot)
        for folder, _, files in os.walk(workspace):
            os.chown(folder, uid, uid)
            for name in files:
                os.chown(os.path.join(folder, name), uid, uid)
    os.chmod(workspace, 0o700)


def python_folders() -> list[str]:
    """The folders of this Python installation and its packages, to bind into the child's view."""
    folders = {sys.prefix, sys.base_prefix, sys.exec_prefix, sys.base_exec_prefix,
               os.path.dirname(os.path.realpath(sys.executable)), *site.getsitepackages()}
    if site.ENABLE_USER_SITE and os.path.isdir(site.getusersitepackages()):
        folders.add(site.getusersitepackages())
    return sorted(folder for folder in folders if os.path.isdir(folder))


def unreachable_by_others(paths: list[str]) -> list[str]:
    """For each of ``paths`` that a user with no claim on it (not owner, not in its group, as the
    sandbox users are) could not reach: one line naming the folder or file that stops it.

    Symbolic links are followed, since a venv's ``python`` is a link to the real interpreter."""
    problems = []
    for path in paths:
        for target in dict.fromkeys([os.path.abspath(path), os.path.realpath(path)]):
            blocker = _first_closed(target)
            if blocker:
                problems.append(f"{path}: {blocker}")
                break
    return problems


def _first_closed(target: str) -> str | None:
    parts = Path(target).parts
    for depth in range(1, len(parts)):
        folder = os.path.join(*parts[:depth])
        try:
            mode = os.stat(folder).st_mode
        except OSError:
            return f"{folder} cannot be read"
        if not mode & 0o001:
            return f"{folder} is closed to other users (mode {mode & 0o777:04o})"
    try:
        mode = os.stat(target).st_mode
    except OSError:
        return None  # nothing there to reach
    needed = 0o005 if os.path.isdir(target) else 0o004
    if mode & needed != needed:
        return f"{target} cannot be read by other users (mode {mode & 0o777:04o})"
    return None


def child_environment(isolation: Isolation, workspace: str, tmp: str) -> dict[str, str]:
    """The child's whole environment: a few of the grader's variables, nothing else of it."""
    env = {name: os.environ[name] for name in PASSED_VARIABLES if name in os.environ}
    env.update(
        PATH="/usr/local/bin:/usr/bin:/bin",
        HOME=tmp,
        TMPDIR=tmp,
        PYTHONPATH=workspace,  # the student's modules and the reference's, nothing else
        PYTHONHASHSEED="0",
        PYTHONDONTWRITEBYTECODE="1",
        PYTHONUNBUFFERED="1",
        OMP_NUM_THREADS="1",  # small networks run no faster on more threads; fewer is lighter
        MKL_NUM_THREADS="1",
        MPLBACKEND="Agg",
    )
    if isolation.drops_user:
        env.update(USER="sandbox", LOGNAME="sandbox")  # getpass works without an account
    return env


def plan(isolation: Isolation, *, root: Path, probe_folder: Path, workspace: Path,
         records_fd: int, slot: int) -> dict:
    """What the launcher's fork builds for a child in a namespace sandbox (``enter_view``)."""
    uid = sandbox_uid(slot) if isolation.drops_user else None
    return {
        "view": True, "user_namespace": isolation.mode == "user-namespaces",
        "root": str(root), "tmpfs_mb": LIMITS.tmpfs_mb, "shm_mb": LIMITS.shm_mb,
        "read_only": python_folders(), "probe_folder": str(probe_folder),
        "probe": "/probe/probe.py", "records_fd": records_fd,
        # In its own user namespace the child keeps the grader's uid outside: it execs a fresh
        # interpreter inside the view, whose file it cannot change (see sandbox._LAUNCHERS).
        "exec": sys.executable if isolation.mode == "user-namespaces" else None,
        "workspace": str(workspace), "uid": uid, "gid": uid,
        "processes": LIMITS.processes if uid is not None else None,
        "environment": child_environment(isolation, "/workspace", "/tmp"),
    }


def user_plan(*, probe: Path, workspace: Path, tmp: Path, records_fd: int, slot: int) -> dict:
    """What the launcher's fork does for a child in ``user`` mode: no view to build, the sandbox
    user, and no sockets but local ones (a seccomp filter), since there is no network namespace."""
    uid = sandbox_uid(slot)
    return {"view": False, "probe": str(probe), "records_fd": records_fd, "exec": None,
            "workspace": str(workspace), "uid": uid, "gid": uid,
            "processes": LIMITS.processes,
            "environment": child_environment(Isolation("user"), str(workspace), str(tmp))}


def launcher_environment() -> dict[str, str]:
    """The launcher's environment: the children's, so that torch and NumPy are imported as a
    child would import them (threads, hash seed, locale), without a PYTHONPATH."""
    env = child_environment(Isolation("none"), "", "/tmp")
    del env["PYTHONPATH"]
    return env


def launcher_command(control_fd: int, *, preload: bool) -> list[str]:
    """The launcher, without the user's site-packages (a child's HOME has none)."""
    return [sys.executable, "-s", str(LAUNCHER), str(control_fd),
            *([] if preload else ["--no-preload"])]


# --- nothing survives a child --------------------------------------------------------------------

def _processes() -> list[int]:
    return [int(name) for name in os.listdir("/proc") if name.isdigit()]


def _uid_of(pid: int) -> int | None:
    try:
        with open(f"/proc/{pid}/status", encoding="ascii") as status:
            for line in status:
                if line.startswith("Uid:"):
                    return int(line.split()[1])  # the real uid
    except (OSError, ValueError):
        return None
    return None


def _namespace_of(pid: int) -> str | None:
    try:
        return os.readlink(f"/proc/{pid}/ns/pid")
    except OSError:
        return None


class PinnedNamespace:
    """A child's PID namespace, held open by the grader until its sweep is done.

    The kernel hands the number of a freed namespace (``pid:[4026532175]``) to the next one made,
    so a sweep by number that runs after the child's namespace is gone would kill the processes
    of another child (another grader's, or another group's). An open descriptor of the namespace
    keeps it, and so its number, alive.
    """

    def __init__(self, fd: int) -> None:
        self.fd = fd
        self.name = os.readlink(f"/proc/self/fd/{fd}")

    def close(self) -> None:
        os.close(self.fd)


def namespace_of_child(pid: int, timeout_s: float = 5.0) -> PinnedNamespace | None:
    """The PID namespace of the first child of the launcher's fork ``pid``, once it exists, pinned;
    the caller closes it after the sweep."""
    deadline = time.monotonic() + timeout_s
    own = _namespace_of(os.getpid())
    while time.monotonic() < deadline:
        try:
            children = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
        except OSError:
            return None  # the fork is gone: its child died with it
        for child in children:
            try:
                found = PinnedNamespace(os.open(f"/proc/{child}/ns/pid", os.O_RDONLY))
            except OSError:
                continue  # that child is gone already
            if found.name != own:
                return found
            found.close()  # not in a namespace of its own (yet)
        time.sleep(0.005)
    return None


def _has_ended(pid: int) -> bool:
    """Every thread of ``pid`` has exited: a zombie, waiting for its parent to reap it (the
    launcher keeps its forks so until the grader is done with them). A process whose main thread
    alone has exited reads as a zombie too, while its other threads run on: that one has not."""
    try:
        tasks = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return True  # gone already
    for task in tasks:
        try:
            with open(f"/proc/{pid}/task/{task}/stat", encoding="ascii", errors="replace") as stat:
                text = stat.read()
        except OSError:
            continue  # that thread is gone
        if text[text.rindex(")") + 2:][:1] not in ("Z", "X"):
            return False
    try:  # a thread started while they were read is running
        return sorted(os.listdir(f"/proc/{pid}/task")) == sorted(tasks)
    except OSError:
        return True


def leftovers(uid: int | None, namespace: str | None) -> list[int]:
    """Processes still running as the sandbox user or inside the child's PID namespace."""
    found = []
    for pid in _processes():
        if pid == os.getpid():
            continue
        if ((uid is not None and _uid_of(pid) == uid)
                or (namespace is not None and _namespace_of(pid) == namespace)) \
                and not _has_ended(pid):
            found.append(pid)
    return found


def sweep(uid: int | None, namespace: str | None, timeout_s: float = 10.0) -> list[int]:
    """Kill every leftover process of a child; returns those that would not die (none, unless
    the kernel is stuck)."""
    deadline = time.monotonic() + timeout_s
    while True:
        found = leftovers(uid, namespace)
        if not found or time.monotonic() > deadline:
            return found
        for pid in found:
            try:
                os.kill(pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
        time.sleep(0.02)


SHARED_SCRATCH = ("/tmp", "/var/tmp", "/dev/shm")
IPC_RMID = 0
# /proc/sysvipc's tables: the id column, and the system call that removes such an object.
SYSV_IPC = {"shm": ("shmid", "shmctl"), "sem": ("semid", "semctl"), "msg": ("msqid", "msgctl")}


def sysv_ipc_of(uid: int) -> list[tuple[str, int]]:
    """(kind, id) of every SysV shared memory segment, semaphore set and message queue that
    ``uid`` owns or created (an owner can hand an object to another uid; its creator stays)."""
    found = []
    for kind, (id_column, _) in SYSV_IPC.items():
        try:
            header, *rows = Path(f"/proc/sysvipc/{kind}").read_text().splitlines()
        except (OSError, ValueError):
            continue
        columns = header.split()
        for row in rows:
            values = dict(zip(columns, row.split(), strict=False))
            try:
                if uid in (int(values["uid"]), int(values["cuid"])):
                    found.append((kind, int(values[id_column])))
            except (KeyError, ValueError):
                continue
    return found


def remove_ipc_of(uid: int) -> list[tuple[str, int]]:
    """Remove the SysV IPC objects of ``uid`` (``user`` mode has no IPC namespace, so they
    outlive the child and could carry its data to the next one); returns those that remain."""
    import ctypes

    libc = ctypes.CDLL(None, use_errno=True)
    for kind, number in sysv_ipc_of(uid):
        call = getattr(libc, SYSV_IPC[kind][1])
        if kind == "sem":
            call(number, 0, IPC_RMID, None)
        else:
            call(number, IPC_RMID, None)
    return sysv_ipc_of(uid)


def remove_files_of(uid: int) -> None:
    """Delete what the sandbox user left in the machine's shared scratch folders and its SysV
    IPC objects (``user`` mode; in a namespace sandbox they were private and are gone already).
    POSIX shared memory and semaphores are files of /dev/shm; POSIX message queues the launcher
    forbids (RLIMIT_MSGQUEUE 0)."""
    remove_ipc_of(uid)
    for folder in SHARED_SCRATCH:
        try:
            entries = list(os.scandir(folder))
        except OSError:
            continue
        for entry in entries:
            try:
                if entry.stat(follow_symlinks=False).st_uid != uid:
                    continue
                remove_tree(entry.path)  # any depth, never through a link
            except OSError:
                pass


ENTRY_BYTES = 4096  # what an entry costs at least, so a flood of empty files is bounded too


def _allocated(info: os.stat_result, seen: set[tuple[int, int]]) -> int:
    key = (info.st_dev, info.st_ino)
    if key in seen:  # a hard link, or a file found twice
        return 0
    seen.add(key)
    return max(info.st_blocks * 512, ENTRY_BYTES)


class TooDeep(Exception):
    """Folders nested deeper than ``LIMITS.folder_depth``: what is below them is not counted
    (a path longer than PATH_MAX cannot even be opened), so the child holding them is stopped."""


def _tree_bytes(folder: str, uid: int | None, seen: set[tuple[int, int]]) -> int:
    """Bytes of the entries under ``folder`` that ``uid`` owns (any owner's when None), in the
    folders where ``uid`` can have made them: its own and those every user may write in (not
    every folder it may pass through: the machine's /tmp holds trees of other users, whose walk
    would be slow and whose depth is no fault of the child's). Walked without recursion;
    ``TooDeep`` past ``LIMITS.folder_depth`` folders."""
    total, pending = 0, [(folder, 0)]
    while pending:
        path, depth = pending.pop()
        if depth > LIMITS.folder_depth:
            raise TooDeep(path)
        try:
            entries = list(os.scandir(path))
        except OSError as error:
            if error.errno == errno.ENAMETOOLONG:
                raise TooDeep(path) from None
            continue
        for entry in entries:
            try:
                info = entry.stat(follow_symlinks=False)
            except OSError:
                continue
            if uid is None or info.st_uid == uid:
                total += _allocated(info, seen)
            if entry.is_dir(follow_symlinks=False) and (
                    uid is None or info.st_uid == uid or info.st_mode & 0o002):
                pending.append((entry.path, depth + 1))
    return total


def disk_bytes(workspace: Path, uid: int | None, namespace: str | None, *, shared: bool,
               excluded: set[tuple[int, int]] = frozenset()) -> int:
    """What a child holds on disk now: its workspace (its tmp included), with ``shared`` (``user``
    mode) what its uid owns in the machine's scratch folders, and the deleted files its processes
    keep open (but ``excluded``, (device, inode) of the grader's own, e.g. the records)."""
    seen = set(excluded)
    total = _tree_bytes(str(workspace), None, seen)
    if shared and uid is not None:
        total += sum(_tree_bytes(folder, uid, seen) for folder in SHARED_SCRATCH)
    for pid in leftovers(uid, namespace):
        try:
            descriptors = os.listdir(f"/proc/{pid}/fd")
        except OSError:
            continue
        for descriptor in descriptors:
            try:
                info = os.stat(f"/proc/{pid}/fd/{descriptor}")
            except OSError:
                continue
            if info.st_nlink == 0 and (info.st_mode & 0o170000) == 0o100000:  # deleted files
                total += _allocated(info, seen)
    return total


def readable_by(uid: int, paths: list[Path]) -> list[str]:
    """Which of ``paths`` the user ``uid`` can list or read (checked as that user)."""
    probe = ("import os, sys\n"
             "for path in sys.argv[1:]:\n"
             "    try:\n"
             "        os.listdir(path) if os.path.isdir(path) else open(path, 'rb').close()\n"
             "    except OSError:\n"
             "        continue\n"
             "    print(path)\n")
    try:
        done = subprocess.run([sys.executable, "-I", "-S", "-c", probe, *map(str, paths)],
                              user=uid, group=uid, extra_groups=[], cwd="/",
                              env={"PATH": "/usr/bin:/bin"}, capture_output=True, text=True,
                              timeout=60)
    except (OSError, subprocess.SubprocessError) as error:
        raise IsolationUnavailable(f"the sandbox user cannot run Python ({error}): its "
                                   "interpreter must be readable by every user") from None
    if done.returncode != 0:
        raise IsolationUnavailable("the sandbox user cannot run Python "
                                   f"({done.stderr.strip()[-300:]})")
    return done.stdout.split()


def check_reachable(isolation: Isolation) -> None:
    """In ``user`` mode, refuse before grading when a sandbox user could not run this Python,
    import its packages or enter the workspaces' folder: every child would fail."""
    if isolation.mode != "user":
        return  # a namespace sandbox binds them into the child's view; "none" runs as the grader
    needed = [sys.executable, *python_folders(), tempfile.gettempdir()]
    problems = unreachable_by_others(needed)
    if problems:
        raise IsolationUnavailable(
            f"the sandbox user cannot reach what student code needs ({problems[0]}): grade with "
            "a Python and a venv that every user can enter (not under a private home folder), "
            "with TMPDIR a folder every user can enter")


def check_protected(isolation: Isolation, paths: list[Path]) -> None:
    """In ``user`` mode, refuse when a sandbox user could read what it must not."""
    if isolation.mode != "user":
        return
    readable = readable_by(sandbox_uid(0), [path for path in paths if path.exists()])
    if readable:
        raise IsolationUnavailable(
            "without namespaces only file permissions protect the grader, and the sandbox "
            f"user can read {', '.join(readable)}: make them unreadable to other users "
            "(chmod -R go-rwx), as the autograder's run_autograder does")
