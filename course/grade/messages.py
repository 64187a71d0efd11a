"""Every sentence the grader writes about a test into a student's results.json, from what the
child process returned: an exception, a full disk, a probe that never reported, a refused skip,
a deadline that ran out, what the code printed.

The rest of what a student reads lives beside the rules that write it: the summary, the table,
the notes on changed given code and the top-level output in ``course/grade/report.py``; the
notes on the submission's files in ``course/grade/submission.py``; each rule's failure (the
``CheckFailed`` texts) in its check in ``course/grade/graded_tests/``; a limit the child hit, as
the sandbox noticed it, in ``course/sandbox/sandbox.py`` (``ChildRun.stopped``). A term's tools
that count messages (``course/term/term.py``) import their prefixes from here.
"""

from __future__ import annotations

import errno
from typing import Any

from course.sandbox.limits import LIMITS
from course.sandbox.sandbox import ChildRun

# How ``error_message`` begins for a TODO left as in the handout (the starter's
# NotImplementedError); the failure table counts such failures apart.
NOT_IMPLEMENTED = "not implemented yet"
# How the grader calls each function the student writes, named where a signature was changed.
SIGNATURES = {
    "update_replay_buffer": "update_replay_buffer(replay_buffer, episode_experience, her_type, "
                            "env_reward_function, num_relabeled=4)",
    "run_episode": "run_episode(env, q_net, steps_per_episode)",
    "train": "train(env, run_dir, config, *, steps_per_episode, ...)",
}


def disk_message(errno_: int | None) -> str | None:
    """The one line for an error of a full disk or of too large a file, naming the limit."""
    limits = LIMITS
    if errno_ == errno.EFBIG:
        return (f"a file your code wrote grew past {limits.file_mb} MB, the largest file the "
                "grader allows (File too large)")
    if errno_ == errno.ENOSPC:
        return (f"the disk ran full (No space left on device): your code may hold "
                f"{limits.disk_mb} MB on disk, workspace and temporary files together")
    return None


def error_message(record: dict[str, Any], run: ChildRun) -> str:
    """A probe whose student code raised (at import or in the call): what, where, and why."""
    error = record["error"]
    kind, message, where = error["type"], error["message"], error.get("where")
    at = f" ({where})" if where else ""
    disk = disk_message(error.get("errno"))
    if disk:
        module = f"importing {record['module']}.py failed: " if record.get("phase") == "import" \
            else ""
        return f"{module}{disk}{at}"
    if record.get("phase") == "import":
        text = f"importing {record['module']}.py failed: {kind}: {message}{at}"
        if error.get("text"):
            text += f"\n    {error['text']}"
        return text
    if kind == "NotImplementedError":
        return f"{NOT_IMPLEMENTED}: {message}{at}"
    if kind == "MemoryError":
        return (f"ran out of memory (the limit is {run.memory_limit_mb} MB){at}; is something "
                "growing without bound?")
    text = f"{kind}: {message}{at}"
    if error.get("signature"):
        function = error["signature"].split("(")[0]
        expected = SIGNATURES.get(function)
        text += f"\nyour function is {error['signature']}"
        if expected:
            text += f"; the grader calls {expected}, as the handout defines it"
    if error.get("traceback"):
        text += f"\n{error['traceback'].rstrip()}"
    return text


def missing_message(probe_id: str, run: ChildRun) -> str:
    """A probe with no record: not run, the channel refused, stopped at a limit, timed out or
    the child died."""
    if run.not_run:
        return run.not_run
    if run.rejected:
        return (f"no result for this test's probe ({probe_id}): the grader stopped reading the "
                f"records of the process running your code at {run.rejected}; code must not "
                "write to the grader's channels")
    running = next((p for p in reversed(run.started) if p not in run.records), probe_id)
    if run.stopped:
        return f"stopped in probe {running}: {run.stopped}"
    if run.timed_out:
        return (f"timed out: your code was still running after {run.time_limit_s:.0f} s "
                f"(in probe {running}); is there a loop that never ends?")
    tail = run.output.strip()[-600:]
    code = run.returncode
    how = f"was killed by signal {-code}" if code is not None and code < 0 else \
        f"exited with status {code}"
    text = (f"the process running your code {how} before this test's probe ({probe_id}) "
            "finished; code must not exit, kill its process or crash the interpreter")
    if code is not None and code < 0:
        text += f" (a memory limit of {run.memory_limit_mb} MB applies)"
    return text + (f"\nlast output:\n{tail}" if tail else "")


def deadline_message(seconds: float | None) -> str:
    """A test whose child never ran: the whole grading's time (``--deadline``) ran out first."""
    return (f"not run: the grader's total time ({seconds:g} s) ran out before this "
            "test's turn, after other tests of your code used their time limits; make "
            "those finish (is there a loop that never ends?)")


def refused_skip_message(environment: str | None, reason: str) -> str:
    """A child skipped a probe for an environment the grader can build: the skip is a failure."""
    return (f"your code raised ImportError while the {environment or 'needed'} "
            f"environment was built ({reason}); the environment is available to the "
            "grader, so this is a failure, not a skip")


def unreadable_message(error: Exception) -> str:
    """A check raised on a value shaped unlike anything it expects."""
    return (f"the grader could not make sense of what your code returned "
            f"({type(error).__name__}: {error})")


def unisolated_note(described: str) -> str:
    """The note of a grade made without isolation (``--isolation none``)."""
    return (f"WARNING: {described}; this grade is not to be "
            "trusted against a submission that attacks the grader")


PRINTED_CHARS = 1500  # of what one child printed, kept in results.json


def printed_message(output: str, output_bytes: int, child: str) -> str:
    """What the code printed while one child ran (``child``: its name), the start of it."""
    kept = output[:PRINTED_CHARS]
    cut = " (only the start is kept)" if output_bytes > len(kept) else ""
    return (f"Your code printed {output_bytes} bytes while running "
            f"{child}{cut}:\n{kept}")
