"""Every limit a child process gets, in one place; the messages name them from here.

The grader sets them: the address space (``DEFAULT_MEMORY_MB``, ``--memory-limit-mb``), the
file size, the disk, the folder depth and the uid's processes (``LIMITS``), and how much of
the child's output and records it reads back (``OUTPUT_CAP``, ``RECORDS_CAP``,
``RECORD_VALUES_CAP``). ``launcher.py`` and ``probe.py`` run by path, apart from the grader,
and import nothing of ``course/``: the launcher's fork gets ``processes`` in its plan and the
probe the memory and file limits in its request; the limits they keep themselves
(``CHILD_OWN_LIMITS``: how much the probe describes, records and steps, that a message queue
and a core file get nothing) are constants of theirs that ``course/tests/test_layout.py``
checks against the values here.

Not here: a group's wall time is part of the group (``TIME_LIMIT_S`` in each module of
``course/grade/graded_tests/``, ``--time-limit`` for all), the whole grading's time is
``grade.Deadline`` (``--deadline``), the training probe's record limits are its arguments
(``graded_tests/training.py``), and the grading process's own address space is ``grade.py``'s
``GRADER_MEMORY_MB``.
"""

from __future__ import annotations

from dataclasses import dataclass

# The child's address space unless --memory-limit-mb says otherwise (probe.apply_limits).
DEFAULT_MEMORY_MB = 4096


@dataclass(frozen=True)
class Limits:
    """Every limit a child gets besides its wall time and address space (``grade.py``'s
    ``--time-limit`` and ``--memory-limit-mb``), in one place; the messages name them."""

    # RLIMIT_NPROC of the sandbox uid, in every mode that drops the user: its processes and
    # threads together (the reference's children peak at about PROCESSES_MEASURED tasks).
    processes: int = 256
    file_mb: int = 256  # RLIMIT_FSIZE: the largest file the child may write (probe.apply_limits)
    # What the sandbox user may hold on disk at once: its workspace, its tmp, and in ``user`` mode
    # what it owns in /tmp, /var/tmp and /dev/shm and its open deleted files; run_probes' watchdog
    # kills the child past it, checking every disk_poll_s.
    disk_mb: int = 512
    disk_poll_s: float = 0.2
    folder_depth: int = 64  # folders nested deeper cannot be walked by path: the child is stopped
    tmpfs_mb: int = 256  # the namespace sandbox's root folder and /tmp, in memory
    shm_mb: int = 64  # the namespace sandbox's /dev/shm, in memory


LIMITS = Limits()
PROCESSES_MEASURED = 3  # tasks of the sandbox uids, the whole reference graded (namespaces)

# What the grading process reads back from one child (sandbox.run_probes).
OUTPUT_CAP = 20_000  # bytes of the child's stdout and stderr kept for the report
RECORDS_CAP = 32 * 1024 * 1024  # bytes of records read back from one child
# JSON values (an upper bound: ``json_values``) in the records of one child. The reference's
# biggest child needs 680,000 (random's hidden probes, 28 MB parsed, about 41 bytes a value); no
# value parses into more than about 80 bytes, so a child's records stay under about 320 MB.
RECORD_VALUES_CAP = 4_000_000

# The limits the child keeps itself, by file: constants of launcher.py and probe.py (which import
# nothing of course/), each equal to its value here (course/tests/test_layout.py).
CHILD_OWN_LIMITS: dict[str, dict[str, int]] = {
    "course/sandbox/launcher.py": {
        "MESSAGE_QUEUE_BYTES": 0,  # RLIMIT_MSGQUEUE: no POSIX message queue, which no sweep finds
    },
    "course/grade/probe.py": {
        "CORE_FILE_BYTES": 0,  # RLIMIT_CORE: no core file of the child's memory
        "MAX_ITEMS": 50_000,  # elements and items described in one value, all told
        "MAX_DEPTH": 6,  # nesting of a described value
        "MAX_STEPS": 10_000,  # env steps in one probe before the env refuses
        "ADDS_FACTOR": 10,  # a relabel probe records at most this many times the expected adds,
        "MAX_EXTRA_ADDS": 20_000,  # and at most this many more
    },
}
