"""One slip costs points once: every rule has one graded test that owns it.

A check judges a list of rules (``aspects``) in order on its probes. A rule the test owns fails
the test. A rule that another test owns (``Owner``) fails this test only where its owner passes,
that is where the slip shows on this test's inputs alone (a hidden test's random episodes, say).
Where the owner fails too, the slip is already charged there: this test passes with a note and
judges nothing after it, since the later rules assume the earlier ones hold (rewards are judged
on goals of the right range, coverage on draws from the right range).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from course.graded_tests.base import Check, CheckFailed, Probe

# Raises CheckFailed if ``aspect`` does not hold on any of ``probes`` (their data by probe id).
Judge = Callable[[Sequence[Probe], str, dict[str, Any]], None]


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


def owned_check(judge: Judge, probes: Sequence[Probe], aspects: Sequence[str],
                owners: Mapping[str, Sequence[Owner]], done: Callable[[dict[str, Any]], str]
                ) -> Check:
    """A check of ``aspects`` on ``probes``; ``owners`` maps the rules it does not own to theirs.

    ``done(data)`` is the note of a pass. The owners' probes must be among the test's probes.
    """

    def check(data: dict[str, Any]) -> str:
        for aspect in aspects:
            try:
                judge(probes, aspect, data)
            except CheckFailed:
                charged = [owner.test for owner in owners.get(aspect, ())
                           if _fails(judge, owner.probes, aspect, data)]
                if not charged:
                    raise
                return (f"not judged here: these inputs break a rule that {charged[0]} owns "
                        "and charges; one slip costs its points once")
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
