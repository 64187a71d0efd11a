"""The types every graded test is made of, and the seeds of their inputs.

A ``Group`` is one child process: a list of probes, each a call of the student's code on inputs
made here, with a time limit. A ``GradedTest`` names the probes it reads and a check that runs in
the grading process on their records: it returns a short note on success and raises
``CheckFailed`` with a message for the student otherwise.

Every probe draws its inputs from a generator of its own, seeded from its id and
``INPUTS_VERSION`` (``probe_rng``): a resubmission meets the same episodes, and adding, removing or
reordering tests changes no other test's inputs, so grades from before and after such a change
stay comparable. Changing ``INPUTS_VERSION`` gives every probe new inputs (a new term).
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

# Part of every probe's seed. Change it (and say so in the release notes) to give every graded
# test new inputs, e.g. for a new term; grades made before and after are then not comparable.
INPUTS_VERSION = "2026.1"


def probe_seed(probe_id: str) -> int:
    """A 64-bit seed that depends only on the probe's id and ``INPUTS_VERSION``."""
    digest = hashlib.sha256(f"{INPUTS_VERSION}\0{probe_id}".encode()).digest()
    return int.from_bytes(digest[:8], "little")


def probe_rng(probe_id: str) -> np.random.Generator:
    """The generator a probe draws its inputs from; no two probes share one."""
    return np.random.default_rng(probe_seed(probe_id))


class CheckFailed(Exception):
    """The student's code did something wrong; the message says what, for the student."""


class Skipped(Exception):
    """The test cannot run on this grader (e.g. MuJoCo missing); it counts for no points."""


@dataclass(frozen=True)
class Probe:
    id: str
    kind: str  # "relabel", "run_episode" or "train": a function of probe.py
    args: dict[str, Any]
    seed: int = 0  # random, NumPy and torch are seeded with it just before the call

    def request(self) -> dict[str, Any]:
        return {"id": self.id, "kind": self.kind, "args": self.args, "seed": self.seed}


@dataclass(frozen=True)
class Group:
    name: str
    probes: tuple[Probe, ...]
    time_limit_s: float


Check = Callable[[dict[str, Any]], str]  # probe id -> its data; returns a note or raises


@dataclass(frozen=True)
class GradedTest:
    name: str
    description: str  # one line for the student: what is tested
    group: str
    probes: tuple[str, ...]  # the probes whose data the check reads
    check: Check
    # The public tests (``tests/FILE.py::test_name``) that check the same rule in the handout;
    # hiding this test in points.json does not hide them (see ``shipping_twins``).
    public_twins: tuple[str, ...] = ()
