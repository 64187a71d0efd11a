"""The graded tests: what each child process runs (probes) and how each record is judged (checks).

A ``Group`` is one child process: a list of probes, each a call of the student's code on inputs
made here, with a time limit. A ``GradedTest`` names the probes it reads and a check that runs in
the grading process on their records: it returns a short note on success and raises
``CheckFailed`` with a message for the student otherwise. Points and visibility come from
``course/points.json``; every test here must have an entry there and the other way round.

The inputs are drawn from fixed seeds, so a resubmission meets the same episodes; checks of the
random strategies test ranges and coverage, never golden values, so any correct random source
passes.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any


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


def build_suite() -> tuple[list[Group], list[GradedTest]]:
    """Every group and test, in the order the report lists them."""
    from course.graded_tests import episodes, relabel, training

    groups: list[Group] = []
    tests: list[GradedTest] = []
    for module in (relabel, episodes, training):
        module_groups, module_tests = module.build()
        groups.extend(module_groups)
        tests.extend(module_tests)
    names = [test.name for test in tests]
    if len(names) != len(set(names)):
        raise ValueError("two graded tests share a name")
    probe_ids = {probe.id: group.name for group in groups for probe in group.probes}
    for test in tests:
        for probe_id in test.probes:
            if probe_ids.get(probe_id) != test.group:
                raise ValueError(f"{test.name}: probe {probe_id} is not in group {test.group}")
    return groups, tests
