"""A point needs evidence, and one slip costs points once: every rule has one test that owns it.

A check first asks each of its probes for evidence (``Evidence``): output that parses, in the
amount the contract asks (every add a transition of the episode and every transition relabeled;
an episode run to its end, with its transitions returned). Output without it, unparseable, empty,
truncated or absent, fails the test whose probe produced it; it is never an excuse. On that
output the check judges every rule of its list (``aspects``). A rule the test owns fails the
test. A rule that another test owns (``Owner``) fails this test only where its owner passes, that
is where the slip shows on this test's inputs alone (a hidden test's random episodes, say); where
the owner fails too, on output that has its own evidence, the slip is already charged there and
this test goes on to judge its other rules. So a test passes only where its probes produced
judgeable output and every rule it owns held on it: breaking one rule on purpose (writing into
the episode, adds that do not parse, an episode that stops at once) earns no other test's points.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from course.grade.graded_tests.base import Check, CheckFailed, Probe

# Raises CheckFailed if ``aspect`` does not hold on any of ``probes`` (their data by probe id).
Judge = Callable[[Sequence[Probe], str, dict[str, Any]], None]
# Raises CheckFailed, saying why, unless the probe's output can be judged at all: it parses, in
# the amount the contract asks (its data by probe id).
Evidence = Callable[[Probe, dict[str, Any]], None]


@dataclass(frozen=True)
class Owner:
    """The graded test that owns a rule, and the probes it judges that rule on."""

    test: str
    probes: tuple[Probe, ...]


def _fails(judge: Judge, probes: Sequence[Probe], aspect: str, data: dict[str, Any]) -> bool:
    try:
        judge(probes, aspect, data)
    except CheckFailed:
        return True
    return False


def _has_evidence(evidence: Evidence, probes: Sequence[Probe], data: dict[str, Any]) -> bool:
    try:
        for probe in probes:
            evidence(probe, data)
    except CheckFailed:
        return False
    return True


def charges(judge: Judge, evidence: Evidence, owner: Owner, aspect: str,
            data: dict[str, Any]) -> bool:
    """Whether ``owner`` charges a slip of ``aspect``: its probes produced judgeable output and
    the rule fails there. An owner whose output has no evidence judged nothing, so it excuses
    nothing."""
    return _has_evidence(evidence, owner.probes, data) and _fails(judge, owner.probes, aspect,
                                                                   data)


def owned_check(judge: Judge, evidence: Evidence, probes: Sequence[Probe],
                aspects: Sequence[str], owners: Mapping[str, Sequence[Owner]],
                done: Callable[[dict[str, Any]], str]) -> Check:
    """A check of ``aspects`` on ``probes``; ``owners`` maps the rules it does not own to theirs.

    ``done(data)`` is the note of a pass. The owners' probes must be among the test's probes.
    """
    if not probes:
        raise ValueError("a check needs at least one probe: a test judges nothing without one")

    def check(data: dict[str, Any]) -> str:
        for probe in probes:  # every probe's output must be judgeable: no evidence, no point
            evidence(probe, data)
        deferred_to = []
        for aspect in aspects:
            try:
                judge(probes, aspect, data)
            except CheckFailed:
                charged = [owner.test for owner in owners.get(aspect, ())
                           if charges(judge, evidence, owner, aspect, data)]
                if not charged:
                    raise
                deferred_to.append(charged[0])
        if deferred_to:
            return (f"passed: these inputs also break a rule that {deferred_to[0]} owns and "
                    "charges (one slip costs its points once); every rule this test owns holds")
        return done(data)

    return check


def probes_read(probes: Sequence[Probe], owners: Mapping[str, Sequence[Owner]],
                aspects: Sequence[str]) -> tuple[str, ...]:
    """The ids of the test's own probes and of its owners' (for the rules it judges), in order."""
    ids = [probe.id for probe in probes]
    for aspect in aspects:
        for owner in owners.get(aspect, ()):
            ids.extend(probe.id for probe in owner.probes)
    return tuple(dict.fromkeys(ids))
