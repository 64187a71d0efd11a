"""The graded tests, assembled into one suite: what each child process runs and how it is judged.

The types they are made of live in ``base``, the inputs every probe is given in ``inputs``;
each module builds its own groups and tests (``relabel``: update_replay_buffer's strategies,
``episodes``: run_episode, ``training``: the whole loop), and ``owners`` makes one test the owner
of each rule, so one slip costs points once.
Points and visibility come from ``course/points.json``; every test here must have an entry there
and the other way round. Checks of the random strategies test ranges and coverage, never golden
values, so any correct random source passes.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from course.grade.graded_tests import episodes, relabel, training
from course.grade.graded_tests.base import GradedTest, Group


def build_suite() -> tuple[list[Group], list[GradedTest]]:
    """Every group and test, in the order the report lists them."""
    groups: list[Group] = []
    tests: list[GradedTest] = []
    for module in (relabel, episodes, training):
        module_groups, module_tests = module.build()
        names = {test.name for test in module_tests}
        unknown = sorted(set(module.PUBLIC_TWINS) - names)
        if unknown:
            raise ValueError(f"{module.__name__}.PUBLIC_TWINS names no graded test: {unknown}")
        groups.extend(module_groups)
        tests.extend(replace(test, public_twins=module.PUBLIC_TWINS.get(test.name, ()))
                     for test in module_tests)
    names = [test.name for test in tests]
    if len(names) != len(set(names)):
        raise ValueError("two graded tests share a name")
    probe_ids = {probe.id: group.name for group in groups for probe in group.probes}
    for test in tests:
        for probe_id in test.probes:
            if probe_ids.get(probe_id) != test.group:
                raise ValueError(f"{test.name}: probe {probe_id} is not in group {test.group}")
    return groups, tests


def shipping_twins(tests: list[GradedTest], points: dict[str, dict[str, Any]],
                   public: str = "visible") -> dict[str, tuple[str, ...]]:
    """Hidden graded tests whose public twins still ship in the handout: name -> twins."""
    return {test.name: test.public_twins for test in tests
            if test.public_twins and points[test.name]["visibility"] != public}
