"""Course tooling: a point needs evidence (``course/grade/graded_tests/owners.py``), checked in
process.

The rule itself on a made-up judge: a test passes only where every probe of its own produced
judgeable output and every rule it owns held there; a rule owned elsewhere is excused only where
its owner charges it on judgeable output of its own. Then each group's evidence and the graded
tests' checks on records made here, without a sandbox: the probes' own recording stand-ins
(``probe.RecordingBuffer``, the scripted env, the logging Q-network) run a fill written in this
file, so a check sees what it would see from a child. Fast: nothing is trained or graded end to
end (``test_nonsense.py`` does that).
"""

from __future__ import annotations

import importlib.util
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
import torch

from course.grade import probe as probe_module
from course.grade.graded_tests import build_suite, episodes, relabel
from course.grade.graded_tests.base import CheckFailed, Probe
from course.grade.graded_tests.owners import Owner, owned_check

MUJOCO = importlib.util.find_spec("mujoco") is not None

# --- the rule, on a made-up judge ------------------------------------------------------------

A, B, C = (Probe(name, "made_up", {}) for name in "ABC")


def made_up(data):
    """A judge and an evidence function reading ``data[probe id]``: {"evidence": bool,
    "broken": the rules that fail on that probe}."""

    def judge(probes, aspect, data):
        for probe in probes:
            if aspect in data[probe.id]["broken"]:
                raise CheckFailed(f"{aspect} fails on {probe.id}")

    def evidence(probe, data):
        if not data[probe.id]["evidence"]:
            raise CheckFailed(f"no evidence on {probe.id}")

    return judge, evidence


def record(evidence=True, *broken):
    return {"evidence": evidence, "broken": set(broken)}


def run(data, probes, aspects, owners=None):
    judge, evidence = made_up(data)
    return owned_check(judge, evidence, probes, aspects, owners or {}, lambda data: "done")(data)


def test_a_test_passes_on_evidence_where_every_rule_it_owns_holds():
    assert run({"A": record()}, [A], ["x", "y"]) == "done"


def test_no_evidence_fails_the_test_even_where_no_rule_fails():
    with pytest.raises(CheckFailed, match="no evidence on A"):
        run({"A": record(False)}, [A], ["x"])


def test_one_probe_without_evidence_fails_the_test_whose_probe_produced_it():
    with pytest.raises(CheckFailed, match="no evidence on B"):
        run({"A": record(), "B": record(False)}, [A, B], ["x"])


def test_a_test_that_owns_no_rule_still_needs_evidence():
    owners = {"x": (Owner("owner", (B,)),)}
    with pytest.raises(CheckFailed, match="no evidence on A"):
        run({"A": record(False, "x"), "B": record(True, "x")}, [A], ["x"], owners)


def test_a_rule_the_test_owns_fails_it():
    with pytest.raises(CheckFailed, match="y fails on A"):
        run({"A": record(True, "y")}, [A], ["x", "y"])


def test_a_slip_its_owner_charges_on_judgeable_output_is_excused():
    owners = {"x": (Owner("owner", (B,)),)}
    note = run({"A": record(True, "x"), "B": record(True, "x")}, [A], ["x", "y"], owners)
    assert "owner owns and charges" in note


def test_a_slip_its_owner_does_not_see_is_charged_here():
    owners = {"x": (Owner("owner", (B,)),)}
    with pytest.raises(CheckFailed, match="x fails on A"):
        run({"A": record(True, "x"), "B": record()}, [A], ["x"], owners)


def test_an_owner_without_evidence_excuses_nothing():
    owners = {"x": (Owner("owner", (B,)),)}
    with pytest.raises(CheckFailed, match="x fails on A"):
        run({"A": record(True, "x"), "B": record(False, "x")}, [A], ["x"], owners)


def test_an_excuse_for_one_rule_excuses_no_other():
    owners = {"x": (Owner("owner", (B,)),)}
    with pytest.raises(CheckFailed, match="y fails on A"):
        run({"A": record(True, "x", "y"), "B": record(True, "x")}, [A], ["x", "y"], owners)


def test_any_owner_that_charges_excuses():
    owners = {"x": (Owner("one", (B,)), Owner("other", (C,)))}
    data = {"A": record(True, "x"), "B": record(), "C": record(True, "x")}
    assert "other owns" in run(data, [A], ["x"], owners)


def test_a_check_without_probes_is_refused():
    judge, evidence = made_up({})
    with pytest.raises(ValueError, match="at least one probe"):
        owned_check(judge, evidence, [], ["x"], {}, lambda data: "done")


# --- records made in process, as a child makes them ---------------------------------------

Fill = Callable[..., None]


def relabel_record(probe: Probe, fill: Fill) -> dict[str, Any]:
    """What ``probe.probe_relabel`` returns for a solution whose relabel TODO is ``fill(add,
    episode, t, num_relabeled, reward_function)``, ``add`` the recording buffer's add."""
    args = probe.args
    states = [np.array(state, dtype=np.float32) for state in args["states"]]
    goal = np.array(args["goal"], dtype=np.float32)
    episode = [(states[t], int(args["actions"][t]), float(args["rewards"][t]), states[t + 1], goal)
               for t in range(len(args["actions"]))]
    before = probe_module.describe(episode)
    reward_function = probe_module.make_reward_function(args["reward"], len(goal))
    buffer = probe_module.RecordingBuffer(probe_module.max_adds(args))
    for t, (state, action, reward, next_state, goal_) in enumerate(episode):
        buffer.add(np.concatenate([state, goal_]), action, reward,
                   np.concatenate([next_state, goal_]))
        fill(buffer.add, episode, t, args["num_relabeled"], reward_function)
    return {"adds": buffer.records, "adds_made": buffer.made, "max_adds": buffer.max_adds,
            "episode_before": before, "episode_after": probe_module.describe(episode)}


def final_correct(add, episode, t, num_relabeled, reward):
    state, action, _, next_state, _ = episode[t]
    new_goal = episode[-1][3]
    add(np.concatenate([state, new_goal]), action, reward(next_state, new_goal),
        np.concatenate([next_state, new_goal]))


def unparseable(add, episode, t, num_relabeled, reward):
    add(0, 0, 0, 0)


def no_adds(add, episode, t, num_relabeled, reward):
    pass


def original_goal_again(add, episode, t, num_relabeled, reward):
    state, action, r, next_state, goal = episode[t]
    add(np.concatenate([state, goal]), action, r, np.concatenate([next_state, goal]))


def random_goals(add, episode, t, num_relabeled, reward):
    state, action, _, next_state, goal = episode[t]
    made_up_goal = np.random.default_rng(t).uniform(-1, 1, goal.shape).astype(np.float32)
    add(np.concatenate([state, made_up_goal]), action, 0.0,
        np.concatenate([next_state, made_up_goal]))


def zeros_of_the_right_shape(add, episode, t, num_relabeled, reward):
    state, _, _, _, goal = episode[t]
    zeros = np.zeros(2 * len(state), dtype=np.float32)
    add(zeros, 0, 0.0, zeros)


def flood(add, episode, t, num_relabeled, reward):
    for _ in range(1000):
        final_correct(add, episode, t, num_relabeled, reward)


def basic_final_probe() -> Probe:
    groups, _ = build_suite()
    return next(p for group in groups for p in group.probes if p.id == "final/basic")


def relabel_evidence(fill: Fill) -> None:
    probe = basic_final_probe()
    relabel.evidence(probe, {probe.id: relabel_record(probe, fill)})


def test_relabel_evidence_holds_for_correct_adds_and_for_made_up_goals_that_parse():
    relabel_evidence(final_correct)
    relabel_evidence(random_goals)  # which goal is the goal rule's business


@pytest.mark.parametrize(("fill", "words"), [
    (unparseable, "should be a NumPy array"),
    (zeros_of_the_right_shape, "is not a transition of the episode"),
    (no_adds, "no relabeled copy"),
    (original_goal_again, "no relabeled copy"),
    (flood, "so the grader stopped recording them"),
])
def test_relabel_output_without_evidence_is_named(fill, words):
    with pytest.raises(CheckFailed, match=words):
        relabel_evidence(fill)


def run_episode_record(probe: Probe, step: Callable[..., Any]) -> dict[str, Any]:
    """What ``probe.probe_run_episode`` returns for run_episode whose loop body is ``step(env,
    q_net, state, goal, experience)``, returning (state, done, reward, success) or None to stop."""
    args = probe.args
    if args["env"] == "bit_flip":
        from bit_flip_env import BitFlipEnv

        inner = BitFlipEnv(num_bits=args["num_bits"])
        inner.reset(seed=args["env_seed"])
    else:
        inner = probe_module.make_scripted_env(args["script"])
    timeline: list[dict[str, Any]] = []
    env = probe_module.make_recording_env(inner, timeline)
    q_net = probe_module.make_linear_q(args["weights"], args["bias"], timeline)
    returned = []
    for call in range(args.get("calls", 1)):
        timeline.append({"event": "call", "index": call})
        observation, _ = env.reset()
        state = np.asarray(observation["observation"], dtype=np.float32)
        goal = np.asarray(observation["desired_goal"], dtype=np.float32)
        experience: list[Any] = []
        total, succeeded = 0.0, False
        for _ in range(args["steps_per_episode"]):
            done = step(env, q_net, state, goal, experience)
            if done is None:
                break
            state, over, reward, success = done
            total += reward
            succeeded = succeeded or success
            if over:
                break
        returned.append(probe_module.describe((experience, total, succeeded)))
    return {"returned": returned, "timeline": timeline}


def greedy(q_net, state, goal):
    with torch.no_grad():
        row = torch.as_tensor(np.concatenate([state, goal])).unsqueeze(0)
        return int(q_net(row).argmax(dim=1).item())


def step_correct(env, q_net, state, goal, experience, action=None):
    action = greedy(q_net, state, goal) if action is None else action
    observation, reward, terminated, truncated, info = env.step(action)
    next_state = np.asarray(observation["observation"], dtype=np.float32)
    experience.append((state, action, float(reward), next_state, goal))
    return next_state, terminated or truncated, float(reward), bool(info["successful_this_state"])


def step_constant_action(env, q_net, state, goal, experience):
    return step_correct(env, q_net, state, goal, experience, action=0)


def never_steps(env, q_net, state, goal, experience):
    return None


def one_step_nothing_stored(env, q_net, state, goal, experience):
    env.step(0)
    return None


def one_step_recorded(env, q_net, state, goal, experience):
    step_correct(env, q_net, state, goal, experience)
    return None


def made_up_transitions(env, q_net, state, goal, experience):
    experience.append((state, 0, -1.0, state, goal))
    return state, False, -1.0, False


def run_episode_probe(probe_id: str) -> Probe:
    groups, _ = build_suite()
    return next(p for group in groups for p in group.probes if p.id == probe_id)


def test_run_episode_evidence_holds_for_a_whole_episode_whatever_its_actions():
    probe = run_episode_probe("episode/greedy")
    for step in (step_correct, step_constant_action):
        episodes.evidence(probe, {probe.id: run_episode_record(probe, step)})


@pytest.mark.parametrize(("step", "words"), [
    (never_steps, "never called env.step"),
    (one_step_nothing_stored, "the episode had not ended"),
    (one_step_recorded, "the episode had not ended"),
    (made_up_transitions, "never called env.step"),
])
def test_run_episode_output_without_evidence_is_named(step, words):
    probe = run_episode_probe("episode/greedy")
    with pytest.raises(CheckFailed, match=words):
        episodes.evidence(probe, {probe.id: run_episode_record(probe, step)})


def test_an_empty_episode_experience_is_no_evidence_even_of_a_whole_episode():
    probe = run_episode_probe("episode/greedy")

    def steps_but_stores_nothing(env, q_net, state, goal, experience):
        observation, _, terminated, truncated, _ = env.step(greedy(q_net, state, goal))
        return (np.asarray(observation["observation"], dtype=np.float32),
                terminated or truncated, 0.0, False)

    data = {probe.id: run_episode_record(probe, steps_but_stores_nothing)}
    with pytest.raises(CheckFailed, match="episode_experience is empty"):
        episodes.evidence(probe, data)
    call = episodes.parse_calls(data[probe.id], probe.args)[0]
    for check in (episodes.check_float32, episodes.check_new_episode):  # no pass on nothing
        with pytest.raises(CheckFailed, match="episode_experience is empty"):
            check(call, probe.args)


def test_success_is_not_judged_over_steps_never_taken():
    probe = run_episode_probe("episode/success_middle")  # success at step 2 of 5
    call = episodes.parse_calls(run_episode_record(probe, one_step_recorded), probe.args)[0]
    with pytest.raises(CheckFailed, match="had not ended"):
        episodes.check_success(call, probe.args)


# --- the graded tests' checks on whole nonsense, in process ------------------------------------

def checks_of(group_prefix: str):
    groups, tests = build_suite()
    probes = {p.id: p for group in groups for p in group.probes}
    chosen = [test for test in tests if test.group.startswith(group_prefix)
              and (MUJOCO or "sawyer" not in test.name)]
    return chosen, probes


def verdicts(group_prefix: str, make: Callable[[Probe], dict[str, Any]]) -> dict[str, str]:
    tests, probes = checks_of(group_prefix)
    data = {}
    found = {}
    for test in tests:
        for probe_id in test.probes:
            if probe_id not in data:
                data[probe_id] = make(probes[probe_id])
        try:
            test.check({probe_id: data[probe_id] for probe_id in test.probes})
            found[test.name] = "passed"
        except CheckFailed as failure:
            found[test.name] = f"failed: {failure}"
    return found


@pytest.mark.parametrize("fill", [final_correct])
def test_correct_final_relabeling_passes_every_final_test(fill):
    found = verdicts("relabel_final", lambda probe: relabel_record(probe, fill))
    assert set(found.values()) == {"passed"}, found


@pytest.mark.parametrize("fill", [unparseable, no_adds, original_goal_again,
                                  zeros_of_the_right_shape])
def test_final_relabeling_that_stores_nothing_judgeable_passes_no_test(fill):
    found = verdicts("relabel_final", lambda probe: relabel_record(probe, fill))
    assert all(verdict.startswith("failed") for verdict in found.values()), found


def test_a_correct_run_episode_passes_every_run_episode_test():
    found = verdicts("run_episode", lambda probe: run_episode_record(probe, step_correct))
    assert set(found.values()) == {"passed"}, found


@pytest.mark.parametrize("step", [never_steps, one_step_nothing_stored, one_step_recorded,
                                  made_up_transitions])
def test_a_run_episode_that_does_not_run_the_episode_passes_no_test(step):
    found = verdicts("run_episode", lambda probe: run_episode_record(probe, step))
    assert all(verdict.startswith("failed") for verdict in found.values()), found
