"""Graded tests of ``update_replay_buffer``: what each HER strategy adds to the replay buffer.

Episodes are built in ``inputs`` and handed to the student's function with a recording buffer
(see ``probe.probe_relabel``); every stored transition is matched back to its episode step by
its state, action and next_state, and its goal to the step whose next_state it is. States are
distinct and the original goal is none of them, so each match is unique.

What a correct solution does, for each transition t of an episode of T steps:
  * store it once as it happened (goal and reward unchanged);
  * final: 1 copy with goal = the next_state of the last transition;
  * future: num_relabeled copies, goal = the next_state of a step drawn uniformly from t..T-1;
  * random: num_relabeled copies, goal = the next_state of a step drawn uniformly from 0..T-1;
  * every copy's reward is env_reward_function(next_state, new goal); the episode is left
    unchanged.

``replay_buffer.add`` copies what it is given, so reusing an array between calls is harmless:
the recording buffer describes each add at once, as the real one copies, and no test looks at
which arrays share memory. The one rule about arrays is that ``episode_experience`` is left
unchanged, and one test per strategy (``episode_unchanged``) checks it; the behaviour tests
(copies, goals, rewards, originals, random episodes) judge what was stored only.
"""

from __future__ import annotations

import functools
import sys
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from course.grade.graded_tests.base import CheckFailed, GradedTest, Group, Probe, Skipped, probe_rng
from course.grade.graded_tests.inputs import (
    bit_flip_episode,
    distance_probe,
    random_relabel_probe,
    relabel_probe,
    sawyer_episode,
)
from course.grade.graded_tests.owners import Owner, owned_check, probes_read
from course.grade.graded_tests.values import finite, integer, number, vector

STRATEGIES = ("final", "future", "random")
NUM_RANDOM_EPISODES = 8  # per strategy, in its random_episodes test
TIME_LIMIT_S = 60.0
REFERENCE_ROOT = Path(__file__).resolve().parents[3]


# The public tests that mirror each graded test (see GradedTest.public_twins).
PUBLIC_TWINS: dict[str, tuple[str, ...]] = {
    "final.copies": (
        "tests/test_update_replay_buffer.py::test_adds_the_right_number_of_transitions",
        "tests/test_update_replay_buffer.py::test_final_adds_one_copy_whatever_num_relabeled",
    ),
    "final.goal":
        ("tests/test_update_replay_buffer.py::test_final_goal_is_the_next_state_of_the_last_transition",),
    "final.reward":
        ("tests/test_update_replay_buffer.py::test_relabeled_reward_is_the_reward_of_next_state_for_the_new_goal",),
    "final.originals":
        ("tests/test_update_replay_buffer.py::test_every_original_transition_is_stored_once_unchanged",),
    "final.episode_unchanged":
        ("tests/test_update_replay_buffer.py::test_episode_experience_is_left_unchanged",),
    "final.length_one":
        ("tests/test_update_replay_buffer.py::test_episode_of_one_step_relabels_with_its_own_next_state",),
    "final.bit_flip_reward":
        ("tests/test_update_replay_buffer.py::test_relabeled_bit_flip_transitions_use_the_env_reward",),
    "future.copies": (
        "tests/test_update_replay_buffer.py::test_adds_the_right_number_of_transitions",
        "tests/test_update_replay_buffer.py::test_num_relabeled_sets_the_copies_of_future_and_random",
    ),
    "future.goal": (
        "tests/test_update_replay_buffer.py::test_future_goals_come_only_from_the_same_or_later_steps",
        "tests/test_update_replay_buffer.py::test_future_includes_the_transition_itself",
    ),
    "future.reward":
        ("tests/test_update_replay_buffer.py::test_relabeled_reward_is_the_reward_of_next_state_for_the_new_goal",),
    "future.originals":
        ("tests/test_update_replay_buffer.py::test_every_original_transition_is_stored_once_unchanged",),
    "future.episode_unchanged":
        ("tests/test_update_replay_buffer.py::test_episode_experience_is_left_unchanged",),
    "future.coverage":
        ("tests/test_update_replay_buffer.py::test_future_goals_cover_every_step_from_t_to_the_end_uniformly",),
    "future.length_one":
        ("tests/test_update_replay_buffer.py::test_episode_of_one_step_relabels_with_its_own_next_state",),
    "future.bit_flip_reward":
        ("tests/test_update_replay_buffer.py::test_relabeled_bit_flip_transitions_use_the_env_reward",),
    "random.copies": (
        "tests/test_update_replay_buffer.py::test_adds_the_right_number_of_transitions",
        "tests/test_update_replay_buffer.py::test_num_relabeled_sets_the_copies_of_future_and_random",
    ),
    "random.goal":
        ("tests/test_update_replay_buffer.py::test_relabeled_goal_is_the_next_state_of_an_episode_step",),
    "random.reward":
        ("tests/test_update_replay_buffer.py::test_relabeled_reward_is_the_reward_of_next_state_for_the_new_goal",),
    "random.originals":
        ("tests/test_update_replay_buffer.py::test_every_original_transition_is_stored_once_unchanged",),
    "random.episode_unchanged":
        ("tests/test_update_replay_buffer.py::test_episode_experience_is_left_unchanged",),
    "random.coverage":
        ("tests/test_update_replay_buffer.py::test_random_goals_cover_the_whole_episode_uniformly",),
    "random.length_one":
        ("tests/test_update_replay_buffer.py::test_episode_of_one_step_relabels_with_its_own_next_state",),
    "random.bit_flip_reward":
        ("tests/test_update_replay_buffer.py::test_relabeled_bit_flip_transitions_use_the_env_reward",),
    "no_hindsight.unchanged": (
        "tests/test_update_replay_buffer.py::test_every_original_transition_is_stored_once_unchanged",
        "tests/test_update_replay_buffer.py::test_episode_experience_is_left_unchanged",
    ),
}


# --- reading what was stored ------------------------------------------------------------------

@dataclass(frozen=True)
class Stored:
    """One transition the student added, matched to its episode step."""

    number: int  # 1-based position among the adds, for messages
    t: int  # the episode step whose state, action and next_state it holds
    original: bool  # its goal is the episode's goal
    goal_index: int | None  # the step whose next_state is its goal, or None
    goal: np.ndarray
    next_state: np.ndarray
    reward: float


def _key(array: np.ndarray) -> tuple[float, ...]:
    return tuple(float(x) for x in array)


def parse(data: dict[str, Any], args: dict[str, Any]) -> list[Stored]:
    states = np.array(args["states"], dtype=np.float64)
    goal = np.array(args["goal"], dtype=np.float64)
    num_steps, dim = len(args["actions"]), states.shape[1]
    made = data["adds_made"]
    if made > len(data["adds"]):  # the probe stopped recording at its limit
        copies = {"no_hindsight": 0, "final": 1}.get(args["her_type"], args["num_relabeled"])
        raise CheckFailed(
            f"update_replay_buffer added {made} transitions; at most {data['max_adds']} are "
            f"expected (a correct solution adds {num_steps * (1 + copies)} for an episode of "
            f"{num_steps} steps with her_type '{args['her_type']}' and num_relabeled="
            f"{args['num_relabeled']}), so the grader stopped recording them")
    step_of = {(_key(states[t]), _key(states[t + 1])): t for t in range(num_steps)}
    next_state_of = {_key(states[t + 1]): t for t in range(num_steps)}
    stored = []
    for number_, add in enumerate(data["adds"], start=1):
        what = f"replay_buffer.add call {number_}"
        observation = vector(add["obs"], f"{what}: observation", 2 * dim)
        next_observation = vector(add["next_obs"], f"{what}: next_observation", 2 * dim)
        action = integer(add["action"], f"{what}: action")
        reward = number(add["reward"], f"{what}: reward")
        state, new_goal = observation[:dim], observation[dim:]
        next_state, next_goal = next_observation[:dim], next_observation[dim:]
        t = step_of.get((_key(state), _key(next_state)))
        if t is None or int(args["actions"][t]) != action:
            raise CheckFailed(
                f"{what}: its (state, action, next_state) is not a transition of the episode; "
                "observations must be concat(state, goal) and concat(next_state, goal)")
        if not np.array_equal(new_goal, next_goal):
            raise CheckFailed(f"{what}: observation and next_observation carry different goals "
                              f"({new_goal.tolist()} and {next_goal.tolist()})")
        stored.append(Stored(number_, t, bool(np.array_equal(new_goal, goal)),
                             next_state_of.get(_key(new_goal)), new_goal, next_state, reward))
    return stored


@functools.cache
def _reference_env(kind: str, state_dim: int) -> Any:
    """The reference environment whose compute_reward is the expected relabeled reward."""
    if str(REFERENCE_ROOT) not in sys.path:
        sys.path.insert(0, str(REFERENCE_ROOT))
    if kind == "bit_flip":
        from bit_flip_env import BitFlipEnv

        return BitFlipEnv(num_bits=state_dim)
    try:
        from sawyer_action_discretize import make_sawyer_reach_discrete
    except ImportError as error:
        raise Skipped(f"the Sawyer environment is not available on this grader: {error}") from None
    return make_sawyer_reach_discrete()


def expected_reward(kind: str, achieved: np.ndarray, desired: np.ndarray) -> float:
    if kind == "distance":
        return float(-np.abs(achieved - desired).sum())
    env = _reference_env(kind, len(achieved))
    return float(env.compute_reward(achieved.astype(np.float32), desired.astype(np.float32), None))


# --- the properties -----------------------------------------------------------------------------

def allowed_goal_steps(her_type: str, t: int, num_steps: int) -> range:
    if her_type == "final":
        return range(num_steps - 1, num_steps)
    if her_type == "future":
        return range(t, num_steps)
    return range(num_steps)


def check_copies(stored: list[Stored], args: dict[str, Any]) -> None:
    her_type, num_steps = args["her_type"], len(args["actions"])
    expected = {"no_hindsight": 0, "final": 1}.get(her_type, args["num_relabeled"])
    copies = Counter(item.t for item in stored if not item.original)
    for t in range(num_steps):
        if copies[t] != expected:
            raise CheckFailed(
                f"her_type '{her_type}', num_relabeled={args['num_relabeled']}, episode of "
                f"{num_steps} steps: transition {t} has {copies[t]} relabeled copies, expected "
                f"{expected}")


def require_copies(stored: list[Stored], args: dict[str, Any]) -> None:
    """No vacuous pass: a check of relabeled copies needs copies of every transition."""
    if args["her_type"] == "no_hindsight":
        return
    having = {item.t for item in stored if not item.original}
    for t in range(len(args["actions"])):
        if t not in having:
            raise CheckFailed(f"her_type '{args['her_type']}': transition {t} has no relabeled "
                              "copy (a copy whose goal differs from the episode's goal), so "
                              f"nothing of '{args['her_type']}' to judge")


def evidence(probe: Probe, data: dict[str, Any]) -> None:
    """What a relabel test needs to judge anything: its record is whole (not cut at the probe's
    limit), every add parses as a transition of the episode with one goal in both observations,
    and every transition is stored, with at least one relabeled copy (a goal other than the
    episode's) for a relabeling strategy. How many copies, which goals and rewards are the rules'
    (``copies``, ``goal``, ...). Adds that do not parse, no copies (a branch left empty, the
    original goal stored again) or a flood fail every test of the strategy: nothing of it was
    done to judge."""
    args = probe.args
    stored = parse(data[probe.id], args)
    her_type, num_steps = args["her_type"], len(args["actions"])
    kept = {item.t for item in stored}
    missing = [t for t in range(num_steps) if t not in kept]
    if missing:
        raise CheckFailed(f"her_type '{her_type}': transition {missing[0]} of the {num_steps}-step "
                          "episode was never stored: nothing of it to judge")
    if her_type != "no_hindsight":
        require_copies(stored, args)


def check_goals(stored: list[Stored], args: dict[str, Any]) -> None:
    her_type, num_steps = args["her_type"], len(args["actions"])
    require_copies(stored, args)
    for item in stored:
        if item.original:
            continue
        if item.goal_index is None:
            raise CheckFailed(
                f"her_type '{her_type}': add call {item.number} (transition {item.t}) has goal "
                f"{np.round(item.goal, 4).tolist()}, which is the next_state of no transition "
                "of the episode (a relabeled goal is the next_state of a transition)")
        allowed = allowed_goal_steps(her_type, item.t, num_steps)
        if item.goal_index not in allowed:
            raise CheckFailed(
                f"her_type '{her_type}', episode of {num_steps} steps: transition {item.t} was "
                f"relabeled with the next_state of transition {item.goal_index}; allowed: "
                f"{allowed.start}..{allowed.stop - 1}")


def check_rewards(stored: list[Stored], args: dict[str, Any]) -> None:
    require_copies(stored, args)
    for item in stored:
        if item.original:
            continue
        reward = finite(item.reward, f"the reward of add call {item.number}")
        expected = expected_reward(args["reward"], item.next_state, item.goal)
        if not np.isclose(reward, expected, rtol=1e-5, atol=1e-6):
            raise CheckFailed(
                f"her_type '{args['her_type']}': add call {item.number} (transition {item.t}) "
                f"stores reward {reward:.6g}, but env_reward_function(next_state, new_goal) "
                f"is {expected:.6g}")


def check_unchanged(data: dict[str, Any]) -> None:
    # The child described the episode before and after the call; they are compared here.
    if data["episode_before"] != data["episode_after"]:
        raise CheckFailed("update_replay_buffer changed episode_experience (an array of it was "
                          "written to, or the list itself changed); the rule is to leave it "
                          "unchanged: copy before modifying")


def check_originals(stored: list[Stored], args: dict[str, Any]) -> None:
    originals = Counter(item.t for item in stored if item.original)
    for t in range(len(args["actions"])):
        if originals[t] != 1:
            raise CheckFailed(f"transition {t} is stored {originals[t]} times with its original "
                              "goal, expected once")
    for item in stored:
        if item.original and not np.isclose(item.reward, args["rewards"][item.t], rtol=1e-6):
            raise CheckFailed(f"transition {item.t} stored with its original goal has reward "
                              f"{item.reward}, not its reward {args['rewards'][item.t]}")


def check_coverage(stored: list[Stored], args: dict[str, Any]) -> None:
    """Every allowed goal step is drawn, each about equally often (loose bounds: +-30%).

    Whether goals come from the allowed steps at all is the goal rule's (``check_goals``)."""
    her_type, num_steps = args["her_type"], len(args["actions"])
    require_copies(stored, args)
    drawn = {t: Counter() for t in range(num_steps)}
    for item in stored:
        if not item.original:
            drawn[item.t][item.goal_index] += 1
    for t, counts in drawn.items():
        allowed = allowed_goal_steps(her_type, t, num_steps)
        expected = sum(counts.values()) / len(allowed)
        for index in allowed:
            if abs(counts[index] - expected) > 0.3 * expected:
                seen = ", ".join(f"{i}: {counts[i]}" for i in allowed)
                raise CheckFailed(
                    f"her_type '{her_type}': over {sum(counts.values())} draws for transition "
                    f"{t}, the goal steps should each come up about {expected:.0f} times "
                    f"(uniform over {allowed.start}..{allowed.stop - 1}); got {{{seen}}}")


# Rules judged on the child's record as it came (still only where it has ``evidence``).
RECORD_ASPECTS = {
    "unchanged": lambda args, data: check_unchanged(data),
}
# Rules judged on the parsed adds.
ASPECTS = {
    "copies": lambda stored, args, data: check_copies(stored, args),
    "goal": lambda stored, args, data: check_goals(stored, args),
    "reward": lambda stored, args, data: check_rewards(stored, args),
    "originals": lambda stored, args, data: check_originals(stored, args),
    "coverage": lambda stored, args, data: check_coverage(stored, args),
}


def judge(probes: Sequence[Probe], aspect: str, data: dict[str, Any]) -> None:
    """Raises CheckFailed if ``aspect`` does not hold for every probe's stored transitions."""
    for probe in probes:
        record = data[probe.id]
        if aspect in RECORD_ASPECTS:
            RECORD_ASPECTS[aspect](probe.args, record)
        else:
            ASPECTS[aspect](parse(record, probe.args), probe.args, record)


def make_check(probes: dict[str, Probe], aspects: tuple[str, ...],
               owners: dict[str, tuple[Owner, ...]] | None = None):
    """A check that parses each probe's adds and tests the given aspects on all of them."""

    def done(data: dict[str, Any]) -> str:
        adds = sum(len(data[probe_id]["adds"]) for probe_id in probes)
        return f"{len(probes)} episode(s), {adds} stored transitions checked"

    return owned_check(judge, evidence, list(probes.values()), aspects, owners or {}, done)


# --- the tests ----------------------------------------------------------------------------------

def _strategy(her_type: str) -> tuple[Group, list[GradedTest]]:
    basic = distance_probe(f"{her_type}/basic", 6, 3, her_type, 4, seed=1)
    seven = distance_probe(f"{her_type}/num_relabeled=7", 5, 3, her_type, 7, as_enum=False,
                           seed=2)
    one = distance_probe(f"{her_type}/one_step", 1, 4, her_type, 3, seed=3)
    randomised = [random_relabel_probe(her_type, i) for i in range(NUM_RANDOM_EPISODES)]
    probes = [basic, seven, one, *randomised]
    draws = {}
    if her_type != "final":
        draws = {
            "public": distance_probe(f"{her_type}/draws", 5, 2, her_type, 1000, seed=4),
            "hidden": distance_probe(f"{her_type}/many_draws", 8, 2, her_type, 1600, seed=5),
        }
        probes.extend(draws.values())
    envs = {
        "bit_flip": relabel_probe(f"bit_flip/{her_type}",
                                  bit_flip_episode(probe_rng(f"bit_flip/{her_type}"), 5, 6),
                                  her_type, 4, seed=20),
        "sawyer": relabel_probe(f"sawyer/{her_type}",
                                sawyer_episode(probe_rng(f"sawyer/{her_type}"), 8),
                                her_type, 4, seed=21),
    }
    probes.extend(envs.values())
    group = Group(f"relabel_{her_type}", tuple(probes), TIME_LIMIT_S)
    owners = {
        "unchanged": (Owner(f"{her_type}.episode_unchanged", (basic, seven)),),
        "copies": (Owner(f"{her_type}.copies", (basic, seven)),),
        "goal": (Owner(f"{her_type}.goal", (basic,)),),
        "reward": (Owner(f"{her_type}.reward", (basic, seven)),),
        "originals": (Owner(f"{her_type}.originals", (basic, seven)),),
    }
    if draws:
        owners["coverage"] = (Owner(f"{her_type}.coverage", (draws["public"],)),)
    tests = []
    for name, description, chosen, aspects in _strategy_tests(her_type, basic, seven, one,
                                                               randomised, draws, envs):
        full_name = f"{her_type}.{name}"
        by_id = {probe.id: probe for probe in chosen}
        # A test judges first that the episode was left unchanged, as every later rule reads
        # the episode; it owns the rules whose owner it is and defers the others.
        deferred = {aspect: owned for aspect, owned in owners.items()
                    if all(owner.test != full_name for owner in owned)}
        tests.append(GradedTest(full_name, description, group.name,
                                probes_read(chosen, deferred, aspects),
                                make_check(by_id, aspects, deferred)))
    return group, tests


def _strategy_tests(her_type: str, basic: Probe, seven: Probe, one: Probe,
                    randomised: list[Probe], draws: dict[str, Probe], envs: dict[str, Probe]
                    ) -> list[tuple[str, str, list[Probe], tuple[str, ...]]]:
    """(name, description, probes, aspects) of each test of one strategy."""
    count = "exactly one relabeled copy" if her_type == "final" else "num_relabeled copies"
    goal_rule = {
        "final": "the next_state of the episode's last transition",
        "future": "the next_state of a transition t' with t <= t' <= T - 1",
        "random": "the next_state of a transition of the episode (0 <= t' <= T - 1)",
    }[her_type]
    also = "; a slip that a public test already charges is not charged again"
    tests = [
        ("copies", f"her_type '{her_type}' adds {count} of each transition", [basic, seven],
         ("unchanged", "copies")),
        ("goal", f"her_type '{her_type}': the relabeled goal is {goal_rule}", [basic],
         ("unchanged", "goal")),
        ("reward", f"her_type '{her_type}': the relabeled reward is "
         "env_reward_function(next_state, new_goal), for the goal the copy carries",
         [basic, seven], ("unchanged", "reward")),
        ("originals", f"her_type '{her_type}': every transition is also stored once as it "
         "happened", [basic, seven], ("unchanged", "originals")),
        ("episode_unchanged", f"her_type '{her_type}': episode_experience is left unchanged "
         "(its list and its arrays)", [basic, seven], ("unchanged",)),
    ]
    if draws:
        tests.append(("coverage", f"her_type '{her_type}': over 1000 draws per transition the "
                      "goal steps cover the allowed range uniformly", [draws["public"]],
                      ("unchanged", "goal", "coverage")))
        tests.append(("many_draws", f"her_type '{her_type}': uniform coverage over 1600 draws "
                      "per transition of an 8-step episode" + also, [draws["hidden"]],
                      ("unchanged", "goal", "coverage")))
    tests.append(("random_episodes", f"her_type '{her_type}' on random episodes of 1 to 12 "
                  "steps and 1 to 7 dimensions, num_relabeled 1 to 6" + also, randomised,
                  ("unchanged", "copies", "goal", "reward", "originals")))
    tests.append(("length_one", f"her_type '{her_type}' on an episode of one step: the goal is "
                  "its own next_state" + also, [one],
                  ("unchanged", "copies", "goal", "reward", "originals")))
    # One test per environment: the reward of the goal each copy carries, whatever goal it is
    # (which goal is the goal test's), from the env's own compute_reward.
    tests.append(("bit_flip_reward", f"her_type '{her_type}' on a bit-flip episode: relabeled "
                  "rewards come from BitFlipEnv.compute_reward" + also, [envs["bit_flip"]],
                  ("unchanged", "reward")))
    tests.append(("sawyer_reward", f"her_type '{her_type}' on a Sawyer reach episode: relabeled "
                  "rewards come from the Sawyer env's compute_reward" + also, [envs["sawyer"]],
                  ("unchanged", "reward")))
    # No test of a strategy passes without evidence (``evidence``): adds that parse, with a
    # relabeled copy of every transition; each test then judges the episode unchanged first.
    return tests


def build() -> tuple[list[Group], list[GradedTest]]:
    # Each strategy's probes, its env probes included, run in a group of its own, so a hang or
    # a crash in one strategy costs only that strategy's tests; no_hindsight (given code) too.
    groups, tests = [], []
    for her_type in STRATEGIES:
        group, strategy_tests = _strategy(her_type)
        groups.append(group)
        tests.extend(strategy_tests)
    plain = distance_probe("no_hindsight/basic", 6, 3, "no_hindsight", 4)
    groups.append(Group("relabel_no_hindsight", (plain,), TIME_LIMIT_S))
    tests.append(GradedTest("no_hindsight.unchanged", "no_hindsight stores each transition once, "
                            "as it happened (given code)", "relabel_no_hindsight", (plain.id,),
                            make_check({plain.id: plain}, ("copies", "originals", "unchanged"))))
    return groups, tests
