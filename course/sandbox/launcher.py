"""The first program of a sandbox: builds the child's view of the machine, drops every privilege,
then replaces itself with the probe. It runs before any student code, as root of fresh mount, PID,
network, IPC and UTS namespaces (made by ``unshare``; see ``course/sandbox/isolation.py``).

    unshare [--user --map-root-user] --mount --pid --net --ipc --uts \\
        python -I -S launcher.py PLAN.json

The launcher forks once: the child is the first process of the new PID namespace, builds the view
and becomes the probe; the parent only waits for it and exits as it did. The child dies with the
parent (``PR_SET_PDEATHSIG``), and every process of the namespace dies with the child, so killing
the launcher ends everything the student's code started.

The plan names a new root folder, what to bind into it and the program to run. The view holds only:
the system folders read-only (``/usr``, ``/etc``, ...), the Python installation read-only, the probe
script read-only at ``/probe``, the workspace read-write at ``/workspace``, a private ``/tmp`` and
``/dev/shm``, a few device nodes and this PID namespace's own ``/proc``. ``pivot_root`` moves into
it and the old root is unmounted, so no path leads back to the grader's files, the export folder,
other workspaces or the results. Then the user becomes the sandbox user (when the grader is root),
every capability is dropped for good and ``no_new_privs`` is set, and the probe is exec'd.

This file runs apart from the grader, so it imports only the standard library.
"""

from __future__ import annotations

import ctypes
import json
import os
import signal
import sys

MS_RDONLY, MS_NOSUID, MS_NODEV, MS_NOEXEC = 0x1, 0x2, 0x4, 0x8
MS_REMOUNT, MS_BIND, MS_REC, MS_PRIVATE = 0x20, 0x1000, 0x4000, 0x40000
MNT_DETACH = 0x2
PR_SET_PDEATHSIG, PR_SET_NO_NEW_PRIVS, PR_CAPBSET_DROP, PR_SET_SECUREBITS = 1, 38, 24, 28
# SECBIT_NOROOT, SECBIT_NO_SETUID_FIXUP, SECBIT_KEEP_CAPS_LOCKED, SECBIT_NO_CAP_AMBIENT_RAISE and
# their locks: uid 0 gets no capabilities back on exec, and nothing can undo that.
SECUREBITS = 0x01 | 0x02 | 0x04 | 0x08 | 0x20 | 0x40 | 0x80
DEVICES = ("null", "zero", "full", "random", "urandom")
LAUNCH_FAILED = 125  # the exit status when the view could not be built (sandbox.py knows it)
# No POSIX message queue: one outlives its process, and no sweep could find it. A constant here,
# since this file imports nothing of course/; it equals course/sandbox/limits.py's value in
# CHILD_OWN_LIMITS (course/tests/test_layout.py checks it).
MESSAGE_QUEUE_BYTES = 0
SYSTEM_FOLDERS = ("/usr", "/bin", "/sbin", "/lib", "/lib32", "/lib64", "/libx32", "/etc")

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


def drop_privileges(plan: dict) -> None:
    if plan.get("uid") is not None:
        limit_processes(plan)
        os.setgroups([])
        os.setresgid(plan["gid"], plan["gid"], plan["gid"])
        os.setresuid(plan["uid"], plan["uid"], plan["uid"])
    else:  # root of a user namespace: keep the uid, lose what root may do
        _check(libc.prctl(PR_SET_SECUREBITS, SECUREBITS, 0, 0, 0), "securebits")
        for capability in range(64):
            if libc.prctl(PR_CAPBSET_DROP, capability, 0, 0, 0) != 0:
                break  # past the last capability this kernel knows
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


def become_probe_as_user(plan: dict) -> None:
    """``user`` mode, where no namespaces can be made: the sandbox user, no network sockets."""
    drop_privileges(plan)
    deny_network()
    os.chdir(plan["workspace"])
    os.execve(plan["python"], [plan["python"], *plan["python_flags"], plan["probe"]],
              plan["environment"])


def become_probe(plan: dict) -> None:
    # Should the parent die before this line, the grader's sweep still finds this namespace.
    _check(libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0), "parent-death signal")
    libc.sethostname(b"sandbox", 7)  # the UTS namespace's own: the host's name stays unknown
    root = build_root(plan)
    enter(root)
    drop_privileges(plan)
    os.chdir("/workspace")
    os.execve(plan["python"], [plan["python"], *plan["python_flags"], "/probe/probe.py"],
              plan["environment"])


def main() -> None:
    with open(sys.argv[1], encoding="utf-8") as file:
        plan = json.load(file)
    if not plan["view"]:
        try:
            become_probe_as_user(plan)
        except OSError as error:
            print(f"sandbox launcher: {error}", file=sys.stderr, flush=True)
        os._exit(LAUNCH_FAILED)
    child = os.fork()
    if child == 0:
        try:
            become_probe(plan)
        except OSError as error:
            print(f"sandbox launcher: {error}", file=sys.stderr, flush=True)
        os._exit(LAUNCH_FAILED)
    _, status = os.waitpid(child, 0)
    if os.WIFSIGNALED(status):  # end as the probe ended, so the grader sees the signal
        number = os.WTERMSIG(status)
        if number not in (signal.SIGKILL, signal.SIGSTOP):
            signal.signal(number, signal.SIG_DFL)
        os.kill(os.getpid(), number)
    os._exit(os.waitstatus_to_exitcode(status))


if __name__ == "__main__":
    main()
