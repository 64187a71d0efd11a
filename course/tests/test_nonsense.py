"""Course tooling: nonsense scores no more than it earns, and course/README.md's nonsense table
is current.

The tables give what grading every row of course/docs/nonsense.py (TODO regions filled with code
that does nothing useful, the reference elsewhere) on every test gives: minutes, since each
submission is trained, so ``python -m course.nonsense --write`` grades the rows and writes the
tables with the digest of their inputs (refusing a grading where a row passes a test a TA would
not pass, or a mix earns more than its parts alone), and a fast test here fails while the grader,
the reference or the parts differ from what that grading read. From the table: no row earns more
than the points a TA gives, the security review's submission earns nothing, and each mix earns no
more than its parts alone. Then Hypothesis assembles submissions from the same parts, one per
region (a few examples, derandomized, so a run repeats), and each, graded here, must earn no more
than the sum of what its parts earn alone, read from the table.
"""

import functools
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from course.docs import graded_tables, nonsense

try:  # a staff package (course/requirements.txt); without it the property test is skipped
    from hypothesis import HealthCheck, Phase, assume, example, given, settings
    from hypothesis import strategies as st
except ImportError:
    given = None

CORRECT = "correct"


@functools.cache
def table_rows():
    return nonsense.read_rows(graded_tables.without_digest(graded_tables.readme_block(
        nonsense.TABLE, nonsense.README.read_text(encoding="utf-8"))))


def alone():
    return {name: table_rows()[name].by_region for name in nonsense.ALONE}


def test_readme_nonsense_tables_were_graded_on_the_current_inputs():
    # The grader, the reference and the parts as the tables' grading read them (by digest): a
    # change to any makes this fail until python -m course.nonsense --write grades them again.
    assert graded_tables.staleness(nonsense.TABLE) is None


def test_readme_nonsense_table_has_a_row_for_every_row():
    assert list(table_rows()) == list(nonsense.ROWS)


def test_the_grader_never_gives_a_row_more_than_the_ta():
    over = {name: (row.grader, row.ta) for name, row in table_rows().items()
            if row.grader > row.ta}
    assert not over, over


def test_the_security_reviews_submission_scores_nothing():
    assert table_rows()["security_review"].grader == 0


@pytest.mark.parametrize("name", nonsense.MIXES)
def test_each_mix_of_the_table_earns_no_more_than_its_parts_alone(name):
    most, per_region = nonsense.bound(alone(), nonsense.ROWS[name])
    row = table_rows()[name]
    assert row.grader <= most, (name, "earned", row.by_region, "alone", per_region)


def _grade_mixes(mixes):
    """Grade submissions of ``mixes`` (each sorted (TODO, part) pairs), two at a time."""
    def grade_one(parts):
        with tempfile.TemporaryDirectory(prefix="nonsense-mix-") as folder:
            return nonsense.graded_tables.grade_all(
                {"mix": nonsense.submission(dict(parts))}, Path(folder), jobs=1)["mix"]

    with ThreadPoolExecutor(2) as pool:
        return dict(zip(mixes, pool.map(grade_one, mixes), strict=True))


if given is None:
    def test_an_assembled_submission_earns_no_more_than_its_parts_alone():
        pytest.skip("Hypothesis is not installed: pip install -r course/requirements.txt")
else:
    def _region_choice(todo):
        return st.sampled_from([CORRECT, *(part for row in nonsense.ALONE.values()
                                           for where, part in row.items() if where == todo)])

    # Each example grades one submission (a minute or two): few examples, derandomized (the
    # same ones every run, no database), no shrinking.
    def _property(check):
        @settings(max_examples=3, deadline=None, derandomize=True, database=None,
                  phases=[Phase.explicit, Phase.generate],
                  suppress_health_check=[HealthCheck.too_slow])
        @given(choice=st.fixed_dictionaries({todo: _region_choice(todo)
                                             for todo in nonsense.TODOS}))
        @example(choice={nonsense.FINAL: "made_up_goal_and_reward", nonsense.FUTURE: CORRECT,
                         nonsense.RANDOM: "original_goal_again",
                         nonsense.STEP: "constant_action"})
        def run(choice):
            parts = {todo: part for todo, part in choice.items() if part != CORRECT}
            assume(len(parts) >= 2)  # one part alone is a row of the table, graded already
            check(tuple(sorted(parts.items())))
        return run

    @pytest.fixture(scope="module")
    def assembled():
        """Every submission the property will draw, graded two at a time: a first pass of the
        property only collects them (derandomized, the second pass draws the same)."""
        drawn = []
        _property(drawn.append)()
        return _grade_mixes(list(dict.fromkeys(drawn)))

    @pytest.mark.slow  # grades each assembled submission end to end
    def test_an_assembled_submission_earns_no_more_than_its_parts_alone(assembled):
        def check(parts):
            grading = assembled[parts]
            most, per_region = nonsense.bound(alone(), dict(parts))
            earned = {nonsense.SHORT[todo] if todo else "training": nonsense.earned(grading, todo)
                      for todo in nonsense.BY_REGION}
            assert grading.score <= most, (parts, "earned", earned, "alone", per_region)

        _property(check)()
