"""The parent of every sandboxed child: a process that imports NumPy and torch once, before any
student code, and forks each child from itself, which then builds its view of the machine, drops
every privilege and runs the probe. A child so starts in a few milliseconds instead of spending
about a second of CPU importing torch, and a full grading starts about ten.

    python -s launcher.py CONTROL_FD        (started by sandbox.py, one per grading process)

What a fork inherits is all this process ever holds: the standard library, NumPy and torch (and
the part of torch the first optimizer step loads), imported with the children's own environment.
It imports nothing of ``course/`` and reads nothing but its control socket, where the grader
sends, for each child, five descriptors: the child's stdin, its stdout (also its stderr), the
records file, a pipe that holds the child's plan and a pipe for its exit status. This process
forks and answers with the fork's pid; it never reads the plan, so no child finds another's in its
memory. When a fork ends, its wait status goes to its status pipe.

The fork starts a session of its own (the grader kills it by process group), dies with this
process, puts its descriptors in place, closes every other one, and reads its plan.

In a namespace sandbox it makes fresh mount, PID, network, IPC and UTS namespaces (and a user
namespace when the grader is not root) and forks once more: that child is the first process of
the new PID namespace and builds the view (``enter_view``), while its parent only waits for it
and ends as it ended. The child dies with its parent (``PR_SET_PDEATHSIG``), and every process of
the namespace dies with the child, so killing the fork ends everything the student's code
started. The plan names a new root folder and what to bind into it. The view holds only: the
system folders read-only (``/usr``, ``/etc``, ...), the Python installation read-only, the probe
script read-only at ``/probe``, the workspace read-write at ``/workspace``, a private ``/tmp`` and
``/dev/shm``, a few device nodes and this PID namespace's own ``/proc``. ``pivot_root`` moves into
it and the old root is unmounted, so no path leads back to the grader's files, the export folder,
other workspaces or the results. Then the user becomes the sandbox user (when the grader is
root), every capability is dropped for good and ``no_new_privs`` is set.

In ``user`` mode, where no namespaces can be made, the fork itself drops the user and installs a
seccomp filter that allows no socket but a local one (``enter_user_sandbox``).

Either way the process that dropped its privileges then runs ``probe.py`` as ``__main__``, with
the plan's environment and the ``sys.path`` a fresh ``python probe.py`` would have had.

This file runs apart from the grader, by path, so it imports only the standard library and the
modules every probe imports.
"""

from __future__ import annotations

import builtins
import ctypes
import fcntl
import importlib.machinery
import json
import os
import resource
import select
import signal
import socket
import sys
import tempfile
import types

MS_RDONLY, MS_NOSUID, MS_NODEV, MS_NOEXEC = 0x1, 0x2, 0x4, 0x8
MS_REMOUNT, MS_BIND, MS_REC, MS_PRIVATE = 0x20, 0x1000, 0x4000, 0x40000
MNT_DETACH = 0x2
PR_SET_PDEATHSIG, PR_SET_DUMPABLE, PR_SET_NO_NEW_PRIVS = 1, 4, 38
PR_CAPBSET_DROP, PR_SET_SECUREBITS = 24, 28
# SECBIT_NOROOT, SECBIT_NO_SETUID_FIXUP, SECBIT_KEEP_CAPS_LOCKED, SECBIT_NO_CAP_AMBIENT_RAISE and
# their locks: uid 0 gets no capabilities back on any exec, and nothing can undo that.
SECUREBITS = 0x01 | 0x02 | 0x04 | 0x08 | 0x20 | 0x40 | 0x80
DEVICES = ("null", "zero", "full", "random", "urandom")
# No POSIX message queue: one outlives its process, and no sweep could find it. A constant here,
# since this file imports nothing of course/; it equals course/sandbox/limits.py's value in
# CHILD_OWN_LIMITS (course/tests/test_layout.py checks it).
MESSAGE_QUEUE_BYTES = 0
SYSTEM_FOLDERS = ("/usr", "/bin", "/sbin", "/lib", "/lib32", "/lib64", "/libx32", "/etc")
CLONE_NEWNS, CLONE_NEWUTS, CLONE_NEWIPC = 0x00020000, 0x04000000, 0x08000000
CLONE_NEWUSER, CLONE_NEWPID, CLONE_NEWNET = 0x10000000, 0x20000000, 0x40000000
NAMESPACES = CLONE_NEWNS | CLONE_NEWPID | CLONE_NEWNET | CLONE_NEWIPC | CLONE_NEWUTS
LAUNCH_FAILED = 125  # the exit status when the sandbox could not be built (sandbox.py knows it)
DESCRIPTORS = 5  # stdin, stdout, records, plan, status: what the grader sends for one child
# The interpreter's own path past the script's folder (course/sandbox/, which no child may
# import from); each child puts its probe's folder and its PYTHONPATH before it.
BASE_PATH = sys.path[1:]

# --- the child's view and privileges ----------------------------------------------------------

# libc as already loaded: ctypes.util.find_library would run a program, whose process would be
# the first of the new PID namespace and end it before the probe's.
libc = ctypes.CDLL(None, use_errno=True)


def _check(result: int, what: str) -> None:
    if result != 0:
        error = ctypes.get_errno()
        raise OSError(error, f"{what}: {os.strerror(error)}")


def mount(source: str | None, target: str, fstype: str | None, flags: int,
          data: str | None = None) -> None:
    def encode(text: str | None) -> bytes | None:
        return text.encode() if text is not None else None

    _check(libc.mount(encode(source), encode(target), encode(fstype), ctypes.c_ulong(flags),
                      encode(data)), f"mount {source} on {target}")


def bind(source: str, target: str, *, writable: bool = False) -> None:
    """Bind ``source`` at ``target`` (made first, as a folder or an empty file), read-only
    unless ``writable``; never with set-user-ID programs or device files."""
    if os.path.isdir(source):
        os.makedirs(target, exist_ok=True)
    else:
        os.makedirs(os.path.dirname(target), exist_ok=True)
        open(target, "a").close()
    mount(source, target, None, MS_BIND | MS_REC)
    flags = MS_BIND | MS_REMOUNT | MS_NOSUID | MS_NODEV | (0 if writable else MS_RDONLY)
    mount(None, target, None, flags)


def build_root(plan: dict) -> str:
    root = plan["root"]
    mount(None, "/", None, MS_REC | MS_PRIVATE)  # nothing done here leaks back to the host
    mount("tmpfs", root, "tmpfs", MS_NOSUID | MS_NODEV, f"size={plan['tmpfs_mb']}m,mode=0755")
    for folder in SYSTEM_FOLDERS:
        if os.path.islink(folder):  # merged /usr: /bin -> usr/bin
            os.symlink(os.readlink(folder), root + folder)
        elif os.path.isdir(folder):
            bind(folder, root + folder)
    # The private /tmp before the Python installation, which may live under /tmp itself.
    os.makedirs(root + "/tmp")
    mount("tmpfs", root + "/tmp", "tmpfs", MS_NOSUID | MS_NODEV,
          f"size={plan['tmpfs_mb']}m,mode=1777")
    for source in plan["read_only"]:  # the Python installation, outside /usr
        if os.path.exists(source) and not os.path.exists(root + source):
            bind(source, root + source)
    bind(plan["probe_folder"], root + "/probe")
    bind(plan["workspace"], root + "/workspace", writable=True)

    os.makedirs(root + "/dev", mode=0o755)
    mount("tmpfs", root + "/dev", "tmpfs", MS_NOSUID | MS_NOEXEC, "size=1m,mode=0755")
    for name in DEVICES:
        bind(f"/dev/{name}", root + f"/dev/{name}", writable=True)
        mount(None, root + f"/dev/{name}", None, MS_BIND | MS_REMOUNT | MS_NOSUID)  # devices
    for name, target in (("fd", "/proc/self/fd"), ("stdin", "/proc/self/fd/0"),
                         ("stdout", "/proc/self/fd/1"), ("stderr", "/proc/self/fd/2")):
        os.symlink(target, root + f"/dev/{name}")
    os.makedirs(root + "/dev/shm")
    mount("tmpfs", root + "/dev/shm", "tmpfs", MS_NOSUID | MS_NODEV,
          f"size={plan.get('shm_mb', 64)}m,mode=1777")
    os.makedirs(root + "/proc")
    mount("proc", root + "/proc", "proc", MS_NOSUID | MS_NODEV | MS_NOEXEC)
    # The root tmpfs read-only; /tmp, /dev/shm and the workspace are mounts of their own.
    mount(None, root, None, MS_BIND | MS_REMOUNT | MS_RDONLY | MS_NOSUID | MS_NODEV)
    return root


def enter(root: str) -> None:
    """Make ``root`` the root of this mount namespace and unmount the old one entirely."""
    os.chdir(root)
    # pivot_root(".", ".") stacks the old root under the new one; unmounting "." then drops it.
    number = {"x86_64": 155, "aarch64": 41}[os.uname().machine]
    _check(libc.syscall(number, b".", b"."), "pivot_root")
    _check(libc.umount2(b".", MNT_DETACH), "unmount the old root")
    os.chdir("/")


def limit_processes(plan: dict) -> None:
    """Before the user is dropped: at most ``processes`` processes and threads of the sandbox
    uid (a fork bomb stops there), and no POSIX message queue, which outlives its process and no
    sweep could find (RLIMIT_MSGQUEUE counts the uid's queues' bytes; 0 allows none)."""
    import resource

    if plan.get("processes") is not None:
        resource.setrlimit(resource.RLIMIT_NPROC, (plan["processes"], plan["processes"]))
    resource.setrlimit(resource.RLIMIT_MSGQUEUE, (MESSAGE_QUEUE_BYTES, MESSAGE_QUEUE_BYTES))


class _CapabilityHeader(ctypes.Structure):
    _fields_ = [("version", ctypes.c_uint32), ("pid", ctypes.c_int)]


class _CapabilityData(ctypes.Structure):
    _fields_ = [("effective", ctypes.c_uint32), ("permitted", ctypes.c_uint32),
                ("inheritable", ctypes.c_uint32)]


CAPABILITY_VERSION_3 = 0x20080522  # linux/capability.h: two 32-bit words of each set
PR_CAP_AMBIENT, PR_CAP_AMBIENT_CLEAR_ALL = 47, 4


def drop_capabilities() -> None:
    """Empty this process's effective, permitted, inheritable and ambient capabilities. The probe
    is not exec'd (it runs in a fork of the launcher), so nothing else would: root of a user
    namespace keeps every capability there until it execs."""
    header = _CapabilityHeader(CAPABILITY_VERSION_3, 0)
    data = (_CapabilityData * 2)()  # all zero
    _check(libc.capset(ctypes.byref(header), data), "capset")
    _check(libc.prctl(PR_CAP_AMBIENT, PR_CAP_AMBIENT_CLEAR_ALL, 0, 0, 0), "ambient capabilities")


def drop_privileges(plan: dict) -> None:
    if plan.get("uid") is not None:
        limit_processes(plan)
        os.setgroups([])
        os.setresgid(plan["gid"], plan["gid"], plan["gid"])
        os.setresuid(plan["uid"], plan["uid"], plan["uid"])
        # Changing the uid cleared these two; an exec would have set the first back. Dumpable,
        # /proc/self is the child's own (the probe raises its oom_score_adj there).
        _check(libc.prctl(PR_SET_DUMPABLE, 1, 0, 0, 0), "dumpable")
        _check(libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0), "parent-death signal")
    else:  # root of a user namespace: keep the uid, lose what root may do
        _check(libc.prctl(PR_SET_SECUREBITS, SECUREBITS, 0, 0, 0), "securebits")
        for capability in range(64):
            if libc.prctl(PR_CAPBSET_DROP, capability, 0, 0, 0) != 0:
                break  # past the last capability this kernel knows
    drop_capabilities()
    _check(libc.prctl(PR_SET_NO_NEW_PRIVS, 1, 0, 0, 0), "no_new_privs")


# A seccomp filter: socket() for any address family but AF_UNIX fails with EPERM, and so does
# io_uring_setup (io_uring can open sockets too); a system call of another ABI kills the process.
AUDIT_ARCH, SOCKET, IO_URING_SETUP = {"x86_64": (0xC000003E, 41, 425),
                                      "aarch64": (0xC00000B7, 198, 425)}[os.uname().machine]
LD_ABS, JEQ, JGE, RET = 0x20, 0x15, 0x35, 0x06
ALLOW, KILL, EPERM = 0x7FFF0000, 0x80000000, 0x00050000 | 1
AF_UNIX = 1
NETWORK_FILTER = (
    (LD_ABS, 0, 0, 4), (JEQ, 1, 0, AUDIT_ARCH), (RET, 0, 0, KILL),  # this ABI only
    (LD_ABS, 0, 0, 0), (JGE, 0, 1, 0x40000000), (RET, 0, 0, KILL),  # no x32 system calls
    (JEQ, 0, 1, IO_URING_SETUP), (RET, 0, 0, EPERM),
    (JEQ, 0, 3, SOCKET), (LD_ABS, 0, 0, 16), (JEQ, 1, 0, AF_UNIX), (RET, 0, 0, EPERM),
    (RET, 0, 0, ALLOW),
)
PR_SET_SECCOMP, SECCOMP_MODE_FILTER = 22, 2


class _Instruction(ctypes.Structure):
    _fields_ = [("code", ctypes.c_ushort), ("jt", ctypes.c_ubyte), ("jf", ctypes.c_ubyte),
                ("k", ctypes.c_uint)]


class _Program(ctypes.Structure):
    _fields_ = [("len", ctypes.c_ushort), ("filter", ctypes.POINTER(_Instruction))]


def deny_network() -> None:
    """No socket but a local one, for this process and all it starts (needs no_new_privs)."""
    instructions = (_Instruction * len(NETWORK_FILTER))(*NETWORK_FILTER)
    program = _Program(len(NETWORK_FILTER), instructions)
    _check(libc.prctl(PR_SET_SECCOMP, SECCOMP_MODE_FILTER, ctypes.byref(program), 0, 0),
           "seccomp network filter")


def enter_user_sandbox(plan: dict) -> None:
    """``user`` mode, where no namespaces can be made: the sandbox user, no network sockets."""
    drop_privileges(plan)
    deny_network()
    os.chdir(plan["workspace"])


def enter_view(plan: dict) -> None:
    """As the first process of fresh namespaces: build the view, move into it, drop every
    privilege."""
    # Should the parent die before this line, the grader's sweep still finds this namespace.
    _check(libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0), "parent-death signal")
    libc.sethostname(b"sandbox", 7)  # the UTS namespace's own: the host's name stays unknown
    root = build_root(plan)
    enter(root)
    drop_privileges(plan)
    os.chdir("/workspace")


def wait_and_end_as(child: int) -> None:
    """Wait for ``child`` and end as it ended, so the grader sees its exit status or signal."""
    _, status = os.waitpid(child, 0)
    if os.WIFSIGNALED(status):
        number = os.WTERMSIG(status)
        if number not in (signal.SIGKILL, signal.SIGSTOP):
            signal.signal(number, signal.SIG_DFL)
        os.kill(os.getpid(), number)
    os._exit(os.waitstatus_to_exitcode(status))


# --- in the fork: the child's launcher -----------------------------------------------------

def place_descriptors(stdin: int, output: int, records: int, records_number: int) -> None:
    """Make ``stdin``, ``output`` (as stdout and stderr) and ``records`` (at ``records_number``,
    the number the request names) this process's only open descriptors."""
    if records_number < 3:
        raise OSError(0, f"records descriptor {records_number} would replace the child's stdio")
    # Above every number that is about to be written, so no dup2 below clobbers a source.
    moved = [fcntl.fcntl(fd, fcntl.F_DUPFD, records_number + 1) for fd in (stdin, output, records)]
    os.dup2(moved[0], 0)
    os.dup2(moved[1], 1)
    os.dup2(moved[1], 2)
    os.dup2(moved[2], records_number)
    os.closerange(3, records_number)
    os.closerange(records_number + 1, resource.getrlimit(resource.RLIMIT_NOFILE)[0])


def read_plan(fd: int) -> dict:
    chunks = []
    while chunk := os.read(fd, 65536):
        chunks.append(chunk)
    os.close(fd)
    return json.loads(b"".join(chunks))


def enter_namespaces(plan: dict) -> None:
    """Make the namespaces the plan asks for; in a user namespace, be its root (the grader's own
    uid outside), as ``unshare --user --map-root-user`` does."""
    flags = NAMESPACES | (CLONE_NEWUSER if plan["user_namespace"] else 0)
    uid, gid = os.getuid(), os.getgid()
    _check(libc.unshare(flags), "unshare")
    if plan["user_namespace"]:
        for name, text in (("setgroups", "deny"), ("uid_map", f"0 {uid} 1"),
                           ("gid_map", f"0 {gid} 1")):
            with open(f"/proc/self/{name}", "w", encoding="ascii") as file:
                file.write(text)


def become_child(descriptors: list[int], ready: int) -> tuple[str, dict[str, str], str | None]:
    """The fork's whole life until the probe runs. Returns, in the process that runs it, the
    probe's path, its environment and the interpreter to exec it with (None: run it here); the
    plan itself goes out of reach (it names the grader's folders)."""
    stdin, output, records, plan_fd = descriptors
    os.setsid()
    _check(libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0), "parent-death signal")
    os.write(ready, b"1")  # in its own process group now: the grader may kill it by that
    os.close(ready)
    plan = read_plan(plan_fd)
    place_descriptors(stdin, output, records, plan["records_fd"])
    if plan["view"]:
        enter_namespaces(plan)
        child = os.fork()  # the first process of the new PID namespace
        if child != 0:
            wait_and_end_as(child)
        enter_view(plan)
    else:
        os.umask(0o077)  # what it makes in the machine's shared /tmp is its own
        enter_user_sandbox(plan)
    return plan["probe"], plan["environment"], plan.get("exec")


def run_probe(probe: str, environment: dict[str, str]) -> None:
    """Run the probe as a fresh ``python probe.py`` would: as a new ``__main__`` module (also
    ``__mp_main__``, as multiprocessing names it when torch imports it), with ``environment``,
    its folder and PYTHONPATH first on ``sys.path``. Nothing of this file stays in
    ``sys.modules``."""
    os.environ.clear()
    os.environ.update(environment)
    tempfile.tempdir = None  # found again from TMPDIR (importing torch asked for it already)
    extra = [folder for folder in environment.get("PYTHONPATH", "").split(os.pathsep) if folder]
    sys.path[:] = [os.path.dirname(probe), *extra, *BASE_PATH]
    sys.argv = [probe]
    main_module = types.ModuleType("__main__")
    main_module.__file__ = probe
    main_module.__loader__ = importlib.machinery.SourceFileLoader("__main__", probe)
    main_module.__builtins__ = builtins
    sys.modules["__main__"] = sys.modules["__mp_main__"] = main_module
    with open(probe, "rb") as file:
        code = compile(file.read(), probe, "exec")
    exec(code, main_module.__dict__)


# --- in this process: the server -----------------------------------------------------------

def preload() -> None:
    """Import what every probe imports, so that no child pays for it. (Not what torch loads at
    the first optimizer step, ``torch._dynamo``, about 1.3 s more: only a training child needs
    it, and a grading of one test would pay it for nothing.)"""
    import numpy  # noqa: F401
    import torch  # noqa: F401


def exit_code(pid: int) -> int | None:
    """The exit code of the fork ``pid`` (minus the signal that killed it), if it has ended,
    leaving it a zombie: its pid, and so its process group, stays taken until ``release``."""
    found = os.waitid(os.P_PID, pid, os.WEXITED | os.WNOHANG | os.WNOWAIT)
    if found is None:
        return None
    return found.si_status if found.si_code == os.CLD_EXITED else -found.si_status


def report_ended(running: dict[int, int]) -> list[int]:
    """Write the exit code of every fork that has ended to its status pipe; returns their pids."""
    ended = []
    for pid in list(running):
        code = exit_code(pid)
        if code is None:
            continue
        status = running.pop(pid)
        try:
            os.write(status, code.to_bytes(4, "little", signed=True))
        except OSError:
            pass  # the grader stopped waiting for this child
        os.close(status)
        ended.append(pid)
    return ended


def fork_child(control: socket.socket, descriptors: list[int],
               running: dict[int, int]) -> list[int] | None:
    """Fork the child these descriptors are for and tell the grader its pid (0: no child). In
    the fork, returns its descriptors: stdin, stdout, records, plan, and the ready pipe."""
    *child_descriptors, status = descriptors
    pid = 0
    try:
        ready_read, ready_write = os.pipe()
        sys.stdout.flush()
        sys.stderr.flush()
        pid = os.fork()
    except OSError:  # out of processes or memory: this child fails, the launcher goes on
        os.close(status)
    else:
        if pid == 0:
            signal.set_wakeup_fd(-1)
            signal.signal(signal.SIGCHLD, signal.SIG_DFL)
            control.detach()  # the descriptor itself is closed with all the others
            os.close(ready_read)
            return [*child_descriptors, ready_write]
        os.close(ready_write)
        os.read(ready_read, 1)  # empty if the fork died before its setsid
        os.close(ready_read)
        running[pid] = status
    for fd in child_descriptors:
        os.close(fd)
    control.sendall(pid.to_bytes(8, "little"))
    return None


def serve(control: socket.socket) -> list[int] | None:
    """Fork a child for each request until the grader closes the socket (returns None then).
    In a fork, returns that child's descriptors.

    Requests: ``fork`` with the five descriptors (answered with the pid, 0 for none), and
    ``release PID``: the grader is done with that fork (it has killed its process group), which
    may be reaped once it has ended."""
    wake_read, wake_write = os.pipe()
    os.set_blocking(wake_read, False)
    os.set_blocking(wake_write, False)
    signal.set_wakeup_fd(wake_write)
    signal.signal(signal.SIGCHLD, lambda number, frame: None)
    running: dict[int, int] = {}  # pid of a fork that has not ended -> its status pipe
    zombies: set[int] = set()  # ended, reported, not yet released
    released: set[int] = set()  # released while still running: reaped when it ends

    def collect() -> None:
        for pid in report_ended(running):
            if pid in released:
                released.discard(pid)
                os.waitpid(pid, 0)
            else:
                zombies.add(pid)

    while True:
        ready, _, _ = select.select([control, wake_read], [], [])
        if wake_read in ready:
            while True:
                try:
                    if not os.read(wake_read, 512):
                        break
                except BlockingIOError:
                    break
        collect()  # also after a fork: it may have ended before it was in ``running``
        if control not in ready:
            continue
        message, descriptors, _, _ = socket.recv_fds(control, 64, DESCRIPTORS)
        if not message:
            return None  # the grader is gone
        if message == b"fork" and len(descriptors) == DESCRIPTORS:
            child = fork_child(control, descriptors, running)
            if child is not None:
                return child
            collect()
            continue
        for fd in descriptors:
            os.close(fd)
        if message == b"fork":  # without its descriptors
            control.sendall((0).to_bytes(8, "little"))
        elif message.startswith(b"release ") and message[8:].isdigit():
            pid = int(message[8:])
            if pid in zombies:
                zombies.discard(pid)
                os.waitpid(pid, 0)
            elif pid in running:
                released.add(pid)


def main() -> None:
    control = socket.socket(fileno=int(sys.argv[1]))
    if "--no-preload" not in sys.argv:
        preload()
    control.sendall(b"ready")
    descriptors = serve(control)
    if descriptors is None:
        return
    *child_descriptors, ready = descriptors
    try:
        probe, environment, interpreter = become_child(child_descriptors, ready)
    except Exception as error:  # no student code has run: a fault of the machine or the plan
        print(f"sandbox launcher: {error}", file=sys.stderr, flush=True)
        os._exit(LAUNCH_FAILED)
    if interpreter:
        os.execve(interpreter, [interpreter, probe], environment)
    run_probe(probe, environment)


if __name__ == "__main__":
    main()
