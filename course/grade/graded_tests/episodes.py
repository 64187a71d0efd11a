"""Graded tests of ``run_episode``: greedy actions, the stored transitions, when episodes end.

The probe (``probe.probe_run_episode``) hands the student's function a recording env and a linear
Q-network ``Q(x) = W x + b`` whose weights come from ``inputs``, and logs one timeline of what
happened: each ``env.reset``, each forward pass of the network (its input) and each ``env.step``
(the action and what the env answered). The checks replay that timeline: with W known, the
greedy action of every step is computed here; with the env's answers known, so are the
transitions, the return, the episode's length and whether it succeeded.

The scripted env moves the state by ``delta[action]``, so the states depend on the actions taken,
and returns float64 observations unless asked otherwise (the transitions must still be float32).

Each instruction of the handout has exactly one test: the network's input (one float32 row,
without gradient tracking), Python int actions, float32 arrays in the transitions, the returned
types (a list, a float, a Python bool). The behaviour tests (greedy actions, transitions, when the
episode stops, success, random episodes, edge cases) judge behaviour only: the actions, the
stored values, the return, success and the length, so one slip of form costs points once.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from course.grade.graded_tests.base import CheckFailed, GradedTest, Group, Probe
from course.grade.graded_tests.inputs import bit_flip_probe, random_episode_probe, scripted_probe
from course.grade.graded_tests.owners import Owner, owned_check, probes_read
from course.grade.graded_tests.values import finite, integer, number, sequence, show, vector

TIME_LIMIT_S = 60.0
NUM_RANDOM_EPISODES = 10  # in the random_episodes test


# The public tests that mirror each graded test (see GradedTest.public_twins).
PUBLIC_TWINS: dict[str, tuple[str, ...]] = {
    "run_episode.greedy_action": (
        "tests/test_run_episode.py::test_takes_the_action_the_network_prefers",
        "tests/test_run_episode.py::test_action_is_the_argmax_over_concat_state_then_goal",
    ),
    "run_episode.network_input":
        ("tests/test_run_episode.py::test_network_sees_one_float32_row_without_gradient_tracking",),
    "run_episode.integer_actions":
        ("tests/test_run_episode.py::test_actions_given_to_the_env_are_integers",),
    "run_episode.transitions":
        ("tests/test_run_episode.py::test_transitions_hold_state_action_reward_next_state_goal",),
    "run_episode.float32": ("tests/test_run_episode.py::test_transition_arrays_are_float32",),
    "run_episode.stops_when_terminated":
        ("tests/test_run_episode.py::test_stops_when_the_episode_terminates",),
    "run_episode.stops_when_truncated":
        ("tests/test_run_episode.py::test_stops_when_the_episode_is_truncated",),
    "run_episode.stops_after_steps_per_episode":
        ("tests/test_run_episode.py::test_stops_after_steps_per_episode",),
    "run_episode.success_at_any_step": (
        "tests/test_run_episode.py::test_success_at_a_middle_step_counts_for_the_episode",
        "tests/test_run_episode.py::test_episode_without_success_is_not_successful",
        "tests/test_run_episode.py::test_success_on_the_last_step_counts",
    ),
    "run_episode.new_episode_each_call":
        ("tests/test_run_episode.py::test_each_call_starts_a_new_episode",),
    "run_episode.bit_flip":
        ("tests/test_run_episode.py::test_greedy_actions_on_bit_flip_match_the_network",),
    "run_episode.return_types":
        ("tests/test_run_episode.py::test_returns_a_list_a_float_and_a_python_bool",),
}


# --- reading the timeline -----------------------------------------------------------------------

@dataclass
class Step:
    action: dict[str, Any]  # as the env received it (described)
    state_before: np.ndarray
    state_after: np.ndarray
    reward: float
    terminated: bool
    truncated: bool
    success: bool
    forwards: list[dict[str, Any]] = field(default_factory=list)  # network calls before it


@dataclass
class Call:
    """One call of run_episode: what the env saw and what the function returned."""

    number: int  # 1-based
    start: np.ndarray
    goal: np.ndarray
    steps: list[Step]
    returned: dict[str, Any]
    steps_per_episode: int

    @property
    def where(self) -> str:
        return f"episode {self.number}" if self.number > 1 else "the episode"

    def expected_length(self) -> int:
        """Steps until terminated or truncated, or steps_per_episode, whichever comes first."""
        for k, step in enumerate(self.steps):
            if step.terminated or step.truncated:
                return min(k + 1, self.steps_per_episode)
        return self.steps_per_episode


def parse_calls(data: dict[str, Any], args: dict[str, Any]) -> list[Call]:
    calls: list[Call] = []
    events: list[list[dict[str, Any]]] = []
    for event in data["timeline"]:
        if event["event"] == "call":
            events.append([])
        else:
            events[-1].append(event)
    for number_, (call_events, returned) in enumerate(
            zip(events, data["returned"], strict=True), start=1):
        resets = [k for k, event in enumerate(call_events) if event["event"] == "reset"]
        if len(resets) != 1 or any(event["event"] == "step" for event in call_events[:resets[0]]):
            raise CheckFailed(f"run_episode call {number_} called env.reset() {len(resets)} "
                              "times; it should reset once, before its first step")
        reset = call_events[resets[0]]
        state = np.array(reset["state"])
        steps: list[Step] = []
        pending: list[dict[str, Any]] = []
        for event in call_events[resets[0] + 1:]:
            if event["event"] == "forward":
                pending.append(event)
            elif event["event"] == "step":
                after = np.array(event["state"])
                steps.append(Step(event["action"], state, after, event["reward"],
                                  event["terminated"], event["truncated"], event["success"],
                                  pending))
                state, pending = after, []
        calls.append(Call(number_, np.array(reset["state"]), np.array(reset["goal"]), steps,
                          returned, args["steps_per_episode"]))
    return calls


def unpack_return(call: Call) -> tuple[list[dict[str, Any]], dict[str, Any], dict[str, Any]]:
    items = sequence(call.returned, "run_episode's return value (episode_experience, "
                                    "episodic_return, succeeded)", 3)
    return items[0], items[1], items[2]


def q_values(args: dict[str, Any], state: np.ndarray, goal: np.ndarray) -> np.ndarray:
    # The network sees float32 inputs; the check uses the same rounding.
    x = np.concatenate([state, goal]).astype(np.float32).astype(np.float64)
    return np.array(args["weights"]) @ x + np.array(args["bias"])


# --- the properties -----------------------------------------------------------------------------

def require_steps(call: Call) -> None:
    """No vacuous pass: a rule about the steps needs the episode's steps, all of them."""
    if len(call.steps) < call.expected_length():
        raise CheckFailed(f"{call.where}: run_episode took {len(call.steps)} steps and returned, "
                          "but the episode had not ended (neither terminated nor truncated, and "
                          f"steps_per_episode = {call.steps_per_episode}): the steps it did not "
                          "take cannot be judged")


def require_transitions(call: Call) -> list[dict[str, Any]]:
    """No vacuous pass: a rule about the stored transitions needs at least one."""
    experience_value, _, _ = unpack_return(call)
    experience = sequence(experience_value, "episode_experience")
    if not experience:
        raise CheckFailed(f"{call.where}: episode_experience is empty after {len(call.steps)} "
                          "steps: no transition to judge")
    return experience


def check_greedy(call: Call, args: dict[str, Any]) -> None:
    require_steps(call)
    for k, step in enumerate(call.steps):
        q = q_values(args, step.state_before, call.goal)
        best = q.max()
        allowed = np.flatnonzero(q >= best - 1e-4 * (1.0 + abs(best)))  # ties within rounding
        action = integer(step.action, f"the action of step {k + 1}")
        if action not in allowed:
            raise CheckFailed(
                f"{call.where}, step {k + 1}: the env was given action {action}, but the greedy "
                f"action for concat(state, goal) is {int(allowed[0])} (Q-values "
                f"{np.round(q, 3).tolist()})")


def check_network_input(call: Call, args: dict[str, Any]) -> None:
    require_steps(call)
    dim = len(call.goal)
    for k, step in enumerate(call.steps):
        if len(step.forwards) != 1:
            raise CheckFailed(f"{call.where}, step {k + 1}: q_net was called {len(step.forwards)} "
                              "times before env.step; call it once per step")
        forward = step.forwards[0]
        tensor = forward["input"]
        if tensor.get("kind") != "array" or not tensor["type"].startswith("torch"):
            raise CheckFailed(f"step {k + 1}: q_net was given {show(tensor)}, not a torch tensor")
        if tensor["dtype"] != "float32" or tensor["shape"] != [1, 2 * dim]:
            raise CheckFailed(f"step {k + 1}: q_net was given a tensor of dtype {tensor['dtype']} "
                              f"and shape {tuple(tensor['shape'])}; expected float32 of shape "
                              f"(1, {2 * dim}): one row concat(state, goal)")
        expected = np.concatenate([step.state_before, call.goal]).astype(np.float32)
        if not np.allclose(tensor["values"], expected, rtol=1e-6, atol=1e-6):
            raise CheckFailed(f"step {k + 1}: q_net's input is not concat(state, goal) of the "
                              "current state")
        if forward["grad_enabled"]:
            raise CheckFailed(f"step {k + 1}: q_net was called with gradient tracking on; "
                              "choose the action under torch.no_grad()")


def check_integer_actions(call: Call, args: dict[str, Any]) -> None:
    require_steps(call)
    for k, step in enumerate(call.steps):
        action = step.action
        if action.get("kind") != "int":
            raise CheckFailed(f"step {k + 1}: env.step was given {show(action)}; give it a "
                              "Python int (e.g. int(tensor.item()))")


def check_length(call: Call, args: dict[str, Any]) -> None:
    expected = call.expected_length()
    taken = len(call.steps)
    if taken < expected:
        raise CheckFailed(f"{call.where}: stopped after {taken} steps, but it had not ended "
                          f"(steps_per_episode = {call.steps_per_episode})")
    if taken > expected:
        last = call.steps[expected - 1]
        why = ("terminated" if last.terminated else "truncated" if last.truncated
               else "reached steps_per_episode")
        raise CheckFailed(f"{call.where}: {why} at step {expected}, but env.step was called "
                          f"{taken} times")
    experience, _, _ = unpack_return(call)
    if experience.get("kind") == "sequence" and experience["length"] != taken:
        raise CheckFailed(f"{call.where}: {taken} steps were taken but episode_experience holds "
                          f"{experience['length']} transitions")


def check_transitions(call: Call, args: dict[str, Any]) -> None:
    experience_value, episodic_return, _ = unpack_return(call)
    experience = sequence(experience_value, "episode_experience")
    if len(experience) != len(call.steps):
        raise CheckFailed(f"{call.where}: {len(call.steps)} steps were taken but "
                          f"episode_experience holds {len(experience)} transitions")
    dim = len(call.goal)
    for k, (item, step) in enumerate(zip(experience, call.steps, strict=True)):
        what = f"{call.where}, transition {k}"
        parts = sequence(item, f"{what} (state, action, reward, next_state, goal)", 5)
        expected = {
            "state": step.state_before, "next_state": step.state_after, "goal": call.goal,
        }
        for name, position in (("state", 0), ("next_state", 3), ("goal", 4)):
            got = vector(parts[position], f"{what}: {name}", dim)
            want = expected[name].astype(np.float32).astype(np.float64)
            if not np.allclose(got, want, rtol=1e-6, atol=1e-7):
                raise CheckFailed(f"{what}: {name} is {np.round(got, 4).tolist()}, but the env's "
                                  f"{name} was {np.round(want, 4).tolist()}")
        action = integer(parts[1], f"{what}: action")
        given = integer(step.action, f"{what}: the action given to the env")
        if action != given:
            raise CheckFailed(f"{what}: the action stored is {action}, but env.step got {given}")
        reward = finite(number(parts[2], f"{what}: reward"), f"{what}: reward")
        if not math.isclose(reward, step.reward, rel_tol=1e-6, abs_tol=1e-7):
            raise CheckFailed(f"{what}: the reward stored is {reward}, the env gave {step.reward}")
    total = finite(number(episodic_return, "episodic_return"), "episodic_return")
    expected_total = sum(step.reward for step in call.steps)
    if not math.isclose(total, expected_total, rel_tol=1e-5, abs_tol=1e-5):
        raise CheckFailed(f"{call.where}: episodic_return is {total}, but the rewards sum to "
                          f"{expected_total:.6g}")


def check_float32(call: Call, args: dict[str, Any]) -> None:
    for k, item in enumerate(require_transitions(call)):
        parts = sequence(item, f"transition {k}", 5)
        for name, position in (("state", 0), ("next_state", 3), ("goal", 4)):
            value = parts[position]
            if value.get("type") != "numpy.ndarray" or value.get("dtype") != "float32":
                raise CheckFailed(f"{call.where}, transition {k}: {name} is {show(value)}; "
                                  "it should be a NumPy float32 array")


def check_success(call: Call, args: dict[str, Any]) -> None:
    _, _, succeeded = unpack_return(call)
    require_steps(call)  # success at a step never taken cannot be known
    taken = call.steps[:call.expected_length()]
    expected = any(step.success for step in taken)
    if succeeded.get("kind") not in ("bool", "int"):  # its type is return_types' business
        raise CheckFailed(f"succeeded should be a bool, got {show(succeeded)}")
    if bool(succeeded["value"]) != expected:
        hits = [k + 1 for k, step in enumerate(taken) if step.success]
        detail = f"the goal was reached at step(s) {hits}" if hits else "the goal was never reached"
        raise CheckFailed(f"{call.where}: succeeded is {succeeded['value']}, but {detail} of "
                          f"{len(taken)}; succeeded means reached at any step")


def check_new_episode(call: Call, args: dict[str, Any]) -> None:
    experience = require_transitions(call)
    first = vector(sequence(experience[0], "transition 0", 5)[0], "the first state",
                   len(call.start))
    if not np.allclose(first, call.start.astype(np.float32), rtol=1e-6, atol=1e-7):
        raise CheckFailed(f"{call.where}: the first state is not the state env.reset() "
                          "returned for this episode")


def check_types(call: Call, args: dict[str, Any]) -> None:
    experience, episodic_return, succeeded = unpack_return(call)
    if experience.get("type") != "builtins.list":
        raise CheckFailed(f"episode_experience should be a list, got {show(experience)}")
    if episodic_return.get("type") not in ("builtins.float", "numpy.float64"):  # float's kin
        raise CheckFailed(f"episodic_return should be a float, got {show(episodic_return)}")
    if succeeded.get("type") != "builtins.bool":
        raise CheckFailed(f"succeeded should be a Python bool (True or False), got "
                          f"{show(succeeded)}; e.g. bool(...) makes one")


def check_evidence(call: Call, args: dict[str, Any]) -> None:
    """What every run_episode test needs to judge anything (``evidence``): the episode was run
    to its end, at least one step, and run_episode returned (episode_experience, episodic_return,
    succeeded) whose transitions parse as (state, action, reward, next_state, goal), at least
    one. How many transitions and which values are the rules' (``length``, ``transitions``, ...);
    episodic_return and succeeded are judged by the rules that read them."""
    if not call.steps:
        raise CheckFailed(f"{call.where}: run_episode never called env.step, so there is "
                          "nothing of the episode to judge")
    require_steps(call)
    dim = len(call.goal)
    for k, item in enumerate(require_transitions(call)):
        what = f"{call.where}, transition {k}"
        parts = sequence(item, f"{what} (state, action, reward, next_state, goal)", 5)
        for name, position in (("state", 0), ("next_state", 3), ("goal", 4)):
            vector(parts[position], f"{what}: {name}", dim)
        integer(parts[1], f"{what}: action")
        number(parts[2], f"{what}: reward")


def evidence(probe: Probe, data: dict[str, Any]) -> None:
    """Raises CheckFailed unless every call of the probe has evidence (``check_evidence``)."""
    for call in parse_calls(data[probe.id], probe.args):
        check_evidence(call, probe.args)


ASPECTS = {
    "greedy": check_greedy, "network_input": check_network_input,
    "integer_actions": check_integer_actions, "length": check_length,
    "transitions": check_transitions, "float32": check_float32, "success": check_success,
    "new_episode": check_new_episode, "types": check_types,
}
BEHAVIOUR = ("length", "greedy", "transitions", "success")  # what the behaviour tests judge


def judge(probes: Sequence[Probe], aspect: str, data: dict[str, Any]) -> None:
    """Raises CheckFailed if ``aspect`` does not hold in every call of every probe."""
    for probe in probes:
        for call in parse_calls(data[probe.id], probe.args):
            ASPECTS[aspect](call, probe.args)


def make_check(probes: list[Probe], aspects: tuple[str, ...],
               owners: dict[str, tuple[Owner, ...]] | None = None):
    def done(data: dict[str, Any]) -> str:
        steps = sum(len(call.steps) for probe in probes
                    for call in parse_calls(data[probe.id], probe.args))
        return f"{len(probes)} run(s), {steps} steps checked"

    return owned_check(judge, evidence, probes, aspects, owners or {}, done)


# --- the tests ----------------------------------------------------------------------------------

def build() -> tuple[list[Group], list[GradedTest]]:
    public = {
        "greedy": scripted_probe("episode/greedy", 3, 5, 8),
        "terminated": scripted_probe("episode/terminated", 2, 4, 10, terminate_at=3,
                                     success_at=(3,)),
        "truncated": scripted_probe("episode/truncated", 2, 4, 10, truncate_at=4),
        "step_limit": scripted_probe("episode/step_limit", 2, 3, 6),
        "success_middle": scripted_probe("episode/success_middle", 2, 4, 5, success_at=(2,)),
        "success_last": scripted_probe("episode/success_last", 2, 4, 5, success_at=(5,)),
        "no_success": scripted_probe("episode/no_success", 2, 4, 5),
        "two_calls": scripted_probe("episode/two_calls", 2, 3, 3, calls=2, truncate_at=3),
        "float32_env": scripted_probe("episode/float32_env", 3, 4, 4, obs_dtype="float32"),
    }
    bit_flip = [bit_flip_probe(f"episode/bit_flip_{bits}", bits) for bits in (8, 5, 12)]
    randomised = [random_episode_probe(i) for i in range(NUM_RANDOM_EPISODES)]
    hidden = {
        "one_step": scripted_probe("episode/one_step", 3, 4, 1),
        "terminated_at_first": scripted_probe("episode/terminated_at_first", 2, 3, 10,
                                              terminate_at=1, success_at=(1,)),
        "success_as_truncated": scripted_probe("episode/success_as_truncated", 2, 4, 10,
                                               truncate_at=6, success_at=(6,)),
        "success_first_only": scripted_probe("episode/success_first_only", 3, 4, 8,
                                             success_at=(1,)),
    }
    # One group: a hidden test reads the public probes of the rules it does not own (to see
    # whether their owner already charges a slip); the grader still runs the probes that only
    # hidden tests read in a child of their own.
    group = Group("run_episode", (*public.values(), *bit_flip, *randomised, *hidden.values()),
                  TIME_LIMIT_S)
    every_public = [*public.values(), *bit_flip]
    success_probes = [public["success_middle"], public["success_last"], public["no_success"],
                      public["terminated"]]
    # The owner of each behaviour rule that other tests judge again on other episodes; the
    # three stopping rules share the length check, each on the episodes of its own ending.
    owners = {
        "greedy": (Owner("run_episode.greedy_action", tuple(every_public)),),
        "transitions": (Owner("run_episode.transitions", (public["greedy"], public["terminated"],
                                                          public["truncated"])),),
        "length": (Owner("run_episode.stops_when_terminated", (public["terminated"],)),
                   Owner("run_episode.stops_when_truncated", (public["truncated"],)),
                   Owner("run_episode.stops_after_steps_per_episode", (public["step_limit"],))),
        "success": (Owner("run_episode.success_at_any_step", tuple(success_probes)),),
    }

    def test(name: str, description: str, chosen: list[Probe], *aspects: str) -> GradedTest:
        full_name = f"run_episode.{name}"
        # A test owns the rules whose owner it is; it defers the others to their owners.
        deferred = {aspect: owned for aspect, owned in owners.items()
                    if all(owner.test != full_name for owner in owned)}
        return GradedTest(full_name, description, group.name,
                          probes_read(chosen, deferred, aspects),
                          make_check(chosen, aspects, deferred))

    also = "; a slip that a public test already charges is not charged again"
    tests = [
        test("greedy_action", "the env gets the greedy action: argmax of q_net over "
             "concat(state, goal)", every_public, "greedy"),
        test("network_input", "q_net gets one float32 row concat(state, goal) per step, without "
             "gradient tracking", [public["greedy"], public["terminated"]], "network_input"),
        test("integer_actions", "env.step gets a Python int", [public["greedy"]],
             "integer_actions"),
        test("transitions", "episode_experience holds (state, action, reward, next_state, goal) "
             "of every step; episodic_return is the sum of the rewards",
             [public["greedy"], public["terminated"], public["truncated"]], "transitions"),
        test("float32", "states, next_states and goals are NumPy float32 arrays, whatever the "
             "env returns", [public["greedy"], public["truncated"]], "float32"),
        test("stops_when_terminated", "the episode ends at the step that returns terminated",
             [public["terminated"]], "length"),
        test("stops_when_truncated", "the episode ends at the step that returns truncated",
             [public["truncated"]], "length"),
        test("stops_after_steps_per_episode", "at most steps_per_episode steps are taken",
             [public["step_limit"]], "length"),
        test("success_at_any_step", "succeeded is True when the goal was reached at any step "
             "(first, middle or last), False otherwise", success_probes, "success"),
        test("new_episode_each_call", "each call resets the env and starts a new episode",
             [public["two_calls"]], "length", "transitions", "new_episode"),
        test("bit_flip", "on the bit-flip env: greedy actions, transitions, length and success"
             + also, bit_flip, "greedy", "length", "transitions", "success"),
        test("return_types", "run_episode returns a list, a float and a Python bool",
             every_public, "types"),
        test("random_episodes", "random episodes: 1 to 8 dimensions, 2 to 7 actions, 1 to 15 "
             "steps, ending by termination, truncation or the step limit" + also, randomised,
             *BEHAVIOUR),
        test("length_one", "episodes of one step: steps_per_episode = 1, and termination at "
             "the first step" + also, [hidden["one_step"], hidden["terminated_at_first"]],
             *BEHAVIOUR),
        test("success_edge_cases", "success on the step that truncates, and success only at the "
             "first step of a longer episode" + also,
             [hidden["success_as_truncated"], hidden["success_first_only"]], "length", "success"),
    ]
    return [group], tests
