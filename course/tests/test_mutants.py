"""Course tooling: the graded tests catch plausible student bugs.

Each mutant is the reference with one TODO region filled with a bug a student might write (a fill
of course/docs/one_slip.py, whose table shows what full grading takes from each); it must lose the
points of the named graded test. Mutants are graded on that test's group only, two at a time.
(One array reused for every relabeled copy is no bug: ``replay_buffer.add`` copies; see
test_alternatives.py.)
"""

from concurrent.futures import ThreadPoolExecutor

import pytest

from course.tests import fills

pytestmark = pytest.mark.slow  # grades submissions end to end

# name -> (its fill in course/docs/one_slip.py, the graded test that must fail)
MUTANTS = {
    "future_from_t_plus_1": ("future_from_t_plus_1", "future.coverage"),
    "future_from_the_past": ("future_from_the_past", "future.goal"),
    "random_limited_to_the_future": ("random_limited_to_the_future", "random.coverage"),
    "reward_on_state": ("reward_on_state", "final.reward"),
    "goal_taken_from_state": ("goal_taken_from_state", "future.goal"),
    "final_uses_the_wrong_transition": ("final_uses_the_wrong_transition", "final.goal"),
    "several_copies_for_final": ("several_copies_for_final", "final.copies"),
    # A missing copy: writes into the episode's goal array, so the episode changes.
    "goal_relabeled_in_place": ("goal_relabeled_in_place", "final.episode_unchanged"),
    "success_only_at_the_last_step": ("success_only_at_the_last_step",
                                      "run_episode.success_at_any_step"),
    "epsilon_greedy_action": ("epsilon_greedy_action", "run_episode.greedy_action"),
    # Only the network's input is made float32.
    "arrays_not_float32": ("float64_observation_kept", "run_episode.float32"),
    "ignores_truncated": ("ignores_truncated", "run_episode.stops_when_truncated"),
    # A missing copy: every transition holds the same state array.
    "state_updated_in_place": ("state_updated_in_place", "run_episode.transitions"),
    "gradient_tracking_on": ("gradient_tracking_on", "run_episode.network_input"),
}


@pytest.fixture(scope="module")
def graded(tmp_path_factory):
    folder = tmp_path_factory.mktemp("mutants")

    def grade_mutant(name):
        return fills.grade_slip_in_group(folder / name, *MUTANTS[name])

    with ThreadPoolExecutor(2) as pool:
        return dict(zip(MUTANTS, pool.map(grade_mutant, MUTANTS), strict=True))


@pytest.mark.parametrize("name", MUTANTS)
def test_mutant_loses_the_points_of_its_named_test(graded, name):
    results = {test.name: test for test in graded[name].tests}
    failing = results[MUTANTS[name][1]]
    assert failing.status == "failed" and failing.score == 0, failing
    assert failing.max_score > 0
    # One bug, not a broken file: other tests of the same group still pass.
    assert any(test.status == "passed" for test in results.values()), \
        {test.name: test.message for test in results.values()}
