"""Course tooling: nonsense scores no more than it earns, and course/README.md's nonsense table
is current.

Every row of course/docs/nonsense.py (TODO regions filled with code that does nothing useful, the
reference elsewhere) is graded on every test, once for this module: minutes, since each
submission is trained. The README's generated tables must be what that grading gives now, and no
row may earn more than the points a TA gives it. Then Hypothesis assembles submissions from the
same parts, one per region (a few examples, derandomized, so a run repeats), and each must earn
no more than the sum of what its parts earn alone, read from the rows already graded; the
table's own mixes are checked the same way.
"""

import functools
import tempfile
from pathlib import Path

import pytest

from course.docs import nonsense

try:  # a staff package (course/requirements.txt); without it the property test is skipped
    from hypothesis import HealthCheck, Phase, assume, example, given, settings
    from hypothesis import strategies as st
except ImportError:
    given = None

pytestmark = pytest.mark.slow  # grades submissions end to end

# (TODO, part) -> the row that grades that part alone
ALONE = {(todo, part): name for name, parts in nonsense.ALONE.items()
         for todo, part in parts.items()}
CORRECT = "correct"


@pytest.fixture(scope="module")
def graded(tmp_path_factory):
    return nonsense.grade_all(nonsense.row_submissions(), tmp_path_factory.mktemp("nonsense"))


def test_readme_nonsense_tables_are_what_grading_the_rows_gives_now(graded):
    readme = nonsense.readme_table(nonsense.README.read_text(encoding="utf-8"))
    now = nonsense.table(graded)
    differ = {row.split(" | ")[0].strip("| `") for row in set(now.splitlines())
              - set(readme.splitlines())}
    said = {name: {test.name: test.message[:200] for test in graded[name].tests
                   if test.status == "passed" and test.score} for name in differ if name in graded}
    assert readme == now, f"run python -m course.nonsense --write; what passed: {said}"


def test_the_grader_never_gives_a_row_more_than_the_ta(graded):
    over = {}
    for name, grading in graded.items():
        ta = nonsense.ta_passes(nonsense.ROWS[name], [test.name for test in grading.tests])
        extra = {test.name: test.message[:200] for test in grading.tests
                 if test.score and test.name not in ta}
        if extra:
            over[name] = extra
    assert not over, over


def test_the_security_reviews_submission_scores_nothing(graded):
    grading = graded["security_review"]
    assert grading.score == 0, {test.name: test.message for test in grading.tests if test.score}


def bound(graded, parts):
    """The most a submission of ``parts`` (TODO -> part) may earn: what each part earns alone in
    its region (the correct code every point of its region), and the training points that every
    part alone keeps; with each region's (earned in ``grading``, bound) for messages."""
    points = nonsense.points()
    total, per_region = 0.0, {}
    for todo in nonsense.TODOS:
        if todo in parts:
            alone = nonsense.earned(graded[ALONE[(todo, parts[todo])]], todo)
        else:
            alone = sum(value for test, value in points.items()
                        if nonsense.region_of(test) == todo)
        per_region[nonsense.SHORT[todo]] = alone
        total += alone
    training = min(nonsense.earned(graded[ALONE[(todo, part)]], None)
                   for todo, part in parts.items())
    per_region["training"] = training
    return total + training, per_region


def assert_within_its_parts(graded, parts, grading):
    most, per_region = bound(graded, parts)
    earned = {nonsense.SHORT[todo]: nonsense.earned(grading, todo) for todo in nonsense.TODOS}
    earned["training"] = nonsense.earned(grading, None)
    assert grading.score <= most, (parts, "earned", earned, "alone", per_region)


@pytest.mark.parametrize("name", nonsense.MIXES)
def test_each_mix_of_the_table_earns_no_more_than_its_parts_alone(graded, name):
    assert_within_its_parts(graded, nonsense.ROWS[name], graded[name])


@functools.cache
def _grade_mix(parts: tuple[tuple[str, str], ...]):
    with tempfile.TemporaryDirectory(prefix="nonsense-mix-") as folder:
        return nonsense.grade_all({"mix": nonsense.submission(dict(parts))}, Path(folder),
                                  jobs=1)["mix"]


if given is None:
    def test_an_assembled_submission_earns_no_more_than_its_parts_alone():
        pytest.skip("Hypothesis is not installed: pip install -r course/requirements.txt")
else:
    def _region_choice(todo):
        return st.sampled_from([CORRECT, *(part for (where, part) in ALONE if where == todo)])

    # Each example grades one submission (a minute or two): few examples, derandomized (the
    # same ones every run, no database), no shrinking.
    @settings(max_examples=3, deadline=None, derandomize=True, database=None,
              phases=[Phase.explicit, Phase.generate],
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
    @given(choice=st.fixed_dictionaries({todo: _region_choice(todo) for todo in nonsense.TODOS}))
    @example(choice={nonsense.FINAL: "made_up_goal_and_reward", nonsense.FUTURE: CORRECT,
                     nonsense.RANDOM: "original_goal_again", nonsense.STEP: "constant_action"})
    def test_an_assembled_submission_earns_no_more_than_its_parts_alone(graded, choice):
        parts = {todo: part for todo, part in choice.items() if part != CORRECT}
        assume(len(parts) >= 2)  # one part alone is a row of the table, graded already
        assert_within_its_parts(graded, parts, _grade_mix(tuple(sorted(parts.items()))))
