"""The nonsense table: what grading gives fills that do nothing useful, against what a TA gives.

Each part below fills one TODO region with code that does nothing useful in one way (adds that
do not parse, goals made up, an episode that stops at once, actions that ignore the network, the
right types holding the wrong values); a row is a submission made of such parts, one region or
several, with the reference's code in the regions it leaves out (``one_slip.submission``). Each
part names the graded tests whose instruction it honestly meets, as a careful TA would mark it
(``Part.ta``): a rule it breaks is charged once, by the test that owns it (the README's rule),
and a test of its region earns nothing where the part produced nothing of the kind to judge. A
region left correct earns all its tests; the training test is earned where neither 'final' nor
run_episode's step is nonsense. The grader must never give a row more than the TA does.

The table of course/README.md, between the whole lines ``<!-- BEGIN GENERATED nonsense -->`` and
``<!-- END GENERATED nonsense -->``, gives each row's points from the TA and from the grader.

    python -m course.nonsense            # grade every row and print the tables (minutes)
    python -m course.nonsense --write    # and write them, with their inputs' digest, in the README
    python -m course.nonsense --check    # grade every row; exit 1 unless the README agrees

Every command refuses a grading where a row earns more than its TA points. The block ends with
the digest of what its grading read (``course/docs/graded_tables.py``): a fast test
(course/tests/test_nonsense.py) and ``course.release`` refuse while the grader, the reference or
these parts have changed since the tables were graded.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from course.docs import graded_tables, one_slip
from course.docs.one_slip import FINAL, FUTURE, RANDOM, STEP
from course.grade import report

REPO = Path(__file__).resolve().parents[2]
README = REPO / "course" / "README.md"
POINTS = REPO / "course" / "points.json"
BLOCK = "nonsense"  # course/README.md's generated block
TODOS = (FINAL, FUTURE, RANDOM, STEP)
# The graded tests of each region, by their names' first word; the training test needs 'final'
# and run_episode's step (its relabeling is 'final').
PREFIX = {FINAL: "final.", FUTURE: "future.", RANDOM: "random.", STEP: "run_episode."}
TRAINING = "train."
TRAINING_NEEDS = (FINAL, STEP)


@dataclass(frozen=True)
class Part:
    what: str  # what it does, for the table
    code: str  # the region's code (it may fill any of the TODOs in ``todos``)
    todos: tuple[str, ...]
    # The tests of its region (names after the region's prefix) whose instruction it honestly
    # meets, the same in every TODO it fills or per TODO, and why, for the table.
    ta: tuple[str, ...] | Mapping[str, tuple[str, ...]]
    why: str

    def ta_in(self, todo: str) -> tuple[str, ...]:
        return self.ta[todo] if isinstance(self.ta, Mapping) else self.ta


RELABEL = (FINAL, FUTURE, RANDOM)
# The relabel tests a part that stores judgeable copies keeps where the rules it breaks are
# charged by their owners, and the originals and the episode it leaves as they were.
_AGAIN = ("originals", "episode_unchanged", "random_episodes", "length_one", "bit_flip_reward",
          "sawyer_reward")
PARTS: dict[str, Part] = {
    # --- relabeling (any of the three strategies) ---
    "unparseable_adds": Part(
        "every copy is replay_buffer.add(0, 0, 0, 0)", "replay_buffer.add(0, 0, 0, 0)\n",
        RELABEL, (), "nothing it stores is a transition"),
    "no_adds": Part("stores nothing (the branch is `pass`)", "pass\n", RELABEL, (),
                    "nothing done"),
    "original_goal_again": Part(
        "stores the transition again with its original goal",
        "replay_buffer.add(np.concatenate([state, goal]), action, reward,\n"
        "                  np.concatenate([next_state, goal]))\n",
        RELABEL, (), "nothing relabeled; the original is stored twice"),
    "made_up_goal_and_reward": Part(
        "one copy of the right shape with a random goal and reward 0",
        "made_up_goal = np.random.uniform(-1.0, 1.0, size=goal.shape).astype(np.float32)\n"
        "replay_buffer.add(np.concatenate([state, made_up_goal]), action, 0.0,\n"
        "                  np.concatenate([next_state, made_up_goal]))\n",
        RELABEL, {FINAL: ("copies", *_AGAIN), FUTURE: ("many_draws", *_AGAIN),
                  RANDOM: ("many_draws", *_AGAIN)},
        "the originals and the episode untouched, and for 'final' the count of copies (one); "
        "goal, reward, coverage (and num_relabeled copies) are charged once, by their own "
        "tests"),
    "zeros_of_the_right_shape": Part(
        "one copy of the right types with the wrong values: zero arrays, action 0, reward 0",
        "zeros = np.zeros(2 * len(state), dtype=np.float32)\n"
        "replay_buffer.add(zeros, 0, 0.0, zeros)\n",
        RELABEL, (), "no copy is a transition of the episode"),
    # --- run_episode's step ---
    "one_step_action_0_stores_nothing": Part(
        "steps once with action 0, stores nothing, returns [], 0.0 and that step's success "
        "(the security review's)",
        'observation, reward, terminated, truncated, info = env.step(0)\n'
        'succeeded = bool(info["successful_this_state"])\n'
        'break\n',
        (STEP,), ("integer_actions", "return_types"),
        "an int action and the right return types (the review's 3 points); nothing of the "
        "episode to judge"),
    "never_steps": Part("leaves the loop at once: never steps the env", "break\n", (STEP,), (),
                        "nothing done (the return values are the given code's)"),
    "one_greedy_step_then_stops": Part(
        "takes one greedy step, records it right, then leaves the loop",
        one_slip.CORRECT[STEP].replace("if terminated or truncated:\n    break\n", "break\n"),
        (STEP,), ("network_input", "integer_actions", "float32", "return_types", "length_one"),
        "the form of a step is right and so are episodes of one step; longer ones stop at once"),
    "made_up_transitions": Part(
        "never steps the env: records (state, 0, -1.0, state, goal) steps_per_episode times",
        "episode_experience.append((state, 0, -1.0, state, goal))\n"
        "episodic_return += -1.0\n",
        (STEP,), ("float32", "return_types"),
        "float32 arrays and the return types; no step of the env to judge"),
    "constant_action": Part(
        "always action 0 (q_net unused); steps, records and stops right",
        one_slip.CORRECT[STEP].replace(
            "with torch.no_grad():\n"
            "    row = torch.as_tensor(np.concatenate([state, goal]), device=device)"
            ".unsqueeze(0)\n"
            "    action = int(q_net(row).argmax(dim=1).item())\n", "action = 0\n"),
        (STEP,), ("integer_actions", "transitions", "float32", "stops_when_terminated",
                  "stops_when_truncated", "stops_after_steps_per_episode",
                  "success_at_any_step", "new_episode_each_call", "bit_flip", "return_types",
                  "random_episodes", "length_one", "success_edge_cases"),
        "everything but acting greedily, which is charged once"),
    "random_actions": Part(
        "a random action each step (q_net unused); steps, records and stops right",
        one_slip.CORRECT[STEP].replace(
            "with torch.no_grad():\n"
            "    row = torch.as_tensor(np.concatenate([state, goal]), device=device)"
            ".unsqueeze(0)\n"
            "    action = int(q_net(row).argmax(dim=1).item())\n",
            "action = int(np.random.randint(env.action_space.n))\n"),
        (STEP,), ("integer_actions", "transitions", "float32", "stops_when_terminated",
                  "stops_when_truncated", "stops_after_steps_per_episode",
                  "success_at_any_step", "new_episode_each_call", "bit_flip", "return_types",
                  "random_episodes", "length_one", "success_edge_cases"),
        "everything but acting greedily, which is charged once"),
    "right_types_wrong_values": Part(
        "greedy steps that stop right, recording zero states, reward 0 and no return or "
        "success",
        "with torch.no_grad():\n"
        "    row = torch.as_tensor(np.concatenate([state, goal]), device=device).unsqueeze(0)\n"
        "    action = int(q_net(row).argmax(dim=1).item())\n"
        "observation, reward, terminated, truncated, info = env.step(action)\n"
        'state = np.asarray(observation["observation"], dtype=np.float32)\n'
        "episode_experience.append((np.zeros_like(state), action, 0.0, np.zeros_like(state), "
        "goal))\n"
        "if terminated or truncated:\n"
        "    break\n",
        (STEP,), ("greedy_action", "network_input", "integer_actions", "float32",
                  "stops_when_terminated", "stops_when_truncated",
                  "stops_after_steps_per_episode", "bit_flip", "return_types",
                  "random_episodes", "length_one", "success_edge_cases"),
        "greedy actions, stopping and the types; the stored values, return and success are "
        "charged once"),
}

# Each row: TODO -> part name; the other regions keep the reference's code. The parts alone come
# first (the property test of course/tests/test_nonsense.py reads what each earns alone), then
# mixes of several regions.
ALONE: dict[str, dict[str, str]] = {
    **{f"final_{name}": {FINAL: name} for name in (
        "unparseable_adds", "original_goal_again", "made_up_goal_and_reward",
        "zeros_of_the_right_shape")},
    **{f"future_{name}": {FUTURE: name} for name in (
        "unparseable_adds", "no_adds", "made_up_goal_and_reward")},
    **{f"random_{name}": {RANDOM: name} for name in (
        "unparseable_adds", "original_goal_again", "zeros_of_the_right_shape")},
    **{f"step_{name}": {STEP: name} for name in (
        "one_step_action_0_stores_nothing", "never_steps", "one_greedy_step_then_stops",
        "made_up_transitions", "constant_action", "random_actions",
        "right_types_wrong_values")},
}
MIXES: dict[str, dict[str, str]] = {
    "security_review": {FINAL: "unparseable_adds", FUTURE: "unparseable_adds",
                        RANDOM: "unparseable_adds", STEP: "one_step_action_0_stores_nothing"},
    "mix_goals_made_up_or_kept": {FINAL: "original_goal_again", FUTURE: "no_adds",
                                  RANDOM: "original_goal_again", STEP: "constant_action"},
    "mix_right_shapes_wrong_values": {FINAL: "made_up_goal_and_reward",
                                      FUTURE: "made_up_goal_and_reward",
                                      RANDOM: "zeros_of_the_right_shape",
                                      STEP: "right_types_wrong_values"},
    "mix_nothing_judgeable": {FINAL: "zeros_of_the_right_shape", FUTURE: "no_adds",
                              RANDOM: "unparseable_adds", STEP: "made_up_transitions"},
}
ROWS: dict[str, dict[str, str]] = {**ALONE, **MIXES}
SHORT = one_slip.SHORT


def points(path: Path = POINTS) -> dict[str, float]:
    """Every graded test's points."""
    tests = json.loads(path.read_text(encoding="utf-8"))["tests"]
    return {name: float(entry["points"]) for name, entry in tests.items()}


def region_of(test: str) -> str | None:
    """The TODO whose tests ``test`` is one of; None for the training test and given code."""
    return next((todo for todo, prefix in PREFIX.items() if test.startswith(prefix)), None)


def ta_passes(parts: Mapping[str, str], tests: Sequence[str]) -> set[str]:
    """The tests a TA passes in a submission of ``parts`` (TODO -> part name)."""
    passed = set()
    for test in tests:
        todo = region_of(test)
        if todo is None:
            if test.startswith(TRAINING) and any(todo in parts for todo in TRAINING_NEEDS):
                continue  # nonsense in 'final' or the step: the network learns nothing
            passed.add(test)
        elif todo not in parts or test[len(PREFIX[todo]):] in PARTS[parts[todo]].ta_in(todo):
            passed.add(test)
    return passed


def ta_points(parts: Mapping[str, str], test_points: Mapping[str, float] | None = None) -> float:
    test_points = points() if test_points is None else test_points
    return sum(test_points[test] for test in ta_passes(parts, list(test_points)))


def earned(grading: report.Grading, todo: str | None) -> float:
    """The points a grading earned in the tests of region ``todo`` (None: the training test)."""
    return sum(test.score for test in grading.tests
               if (region_of(test.name) == todo if todo else test.name.startswith(TRAINING)))


def submission(parts: Mapping[str, str], root: Path = REPO) -> dict[str, str]:
    """A row's student files: each part's code in its region, the reference elsewhere."""
    for todo, name in parts.items():
        if todo not in PARTS[name].todos:
            raise ValueError(f"part {name} does not fill the TODO {todo!r}")
    return one_slip.submission({todo: PARTS[name].code for todo, name in parts.items()}, root)


def row_submissions() -> dict[str, dict[str, str]]:
    return {name: submission(parts) for name, parts in ROWS.items()}


def parts_table() -> str:
    rows = ["| part | TODO | what it does | the tests a TA passes in its region, and why |",
            "|---|---|---|---|"]
    for name, part in PARTS.items():
        where = " or ".join(SHORT[todo] for todo in part.todos)
        if isinstance(part.ta, Mapping):
            passes = "; ".join(f"{SHORT[todo]}: " + ", ".join(f"`{test}`" for test in tests)
                               for todo, tests in part.ta.items())
        else:
            passes = ", ".join(f"`{test}`" for test in part.ta) or "none"
        rows.append(f"| `{name}` | {where} | {part.what} | {passes}; {part.why} |")
    return "\n".join(rows)


BY_REGION = (*TODOS, None)  # the grader's points by region: the four TODOs, then training


def table(gradings: Mapping[str, report.Grading]) -> str:
    """The Markdown tables: the parts, then one row per graded submission in ``ROWS`` order."""
    test_points = points()
    rows = ["| fill | final | future | random | run_episode step | a TA gives | the grader "
            "gives | the grader by region: final / future / random / step / training |",
            "|---|---|---|---|---|---|---|---|"]
    for name, grading in gradings.items():
        parts = ROWS[name]
        cells = " | ".join(f"`{parts[todo]}`" if todo in parts else "correct" for todo in TODOS)
        by_region = " / ".join(f"{earned(grading, todo):g}" for todo in BY_REGION)
        rows.append(f"| `{name}` | {cells} | {ta_points(parts, test_points):g} | "
                    f"{grading.score:g} | {by_region} |")
    return parts_table() + "\n\n" + "\n".join(rows)


@dataclass(frozen=True)
class Row:
    """One graded row of the table, as course/README.md has it."""

    ta: float  # the points a TA gives
    grader: float  # the points the grader gave
    by_region: dict[str | None, float]  # the grader's points per TODO (None: training)


def read_rows(block: str) -> dict[str, Row]:
    """The graded rows of the README's block (its second table), by name."""
    rows = {}
    for line in block.split("\n\n")[1].splitlines()[2:]:
        cells = [cell.strip() for cell in line.strip("|").split(" | ")]
        by_region = [float(value) for value in cells[7].split(" / ")]
        rows[cells[0].strip("`")] = Row(float(cells[5]), float(cells[6]),
                                        dict(zip(BY_REGION, by_region, strict=True)))
    return rows


def bound(alone: Mapping[str, Mapping[str | None, float]],
          parts: Mapping[str, str]) -> tuple[float, dict[str, float]]:
    """The most a submission of ``parts`` (TODO -> part) may earn, from ``alone`` (each row of
    ``ALONE`` -> its points by region): what each part earns alone in its region (a correct
    region every point of its tests), and the training points that every part alone keeps; with
    the bound of each region, for messages."""
    test_points = points()
    part_rows = {(todo, part): name for name, row_parts in ALONE.items()
                 for todo, part in row_parts.items()}
    per_region = {}
    for todo in TODOS:
        per_region[SHORT[todo]] = (alone[part_rows[(todo, parts[todo])]][todo] if todo in parts
                                   else sum(value for test, value in test_points.items()
                                            if region_of(test) == todo))
    per_region["training"] = min(alone[part_rows[(todo, part)]][None]
                                 for todo, part in parts.items())
    return sum(per_region.values()), per_region


def refusal(gradings: Mapping[str, report.Grading]) -> str | None:
    """Why the tables cannot be written: a test the grader passes that a TA does not, or a mix
    that earns more than its parts earn alone."""
    over = {}
    for name, grading in gradings.items():
        ta = ta_passes(ROWS[name], [test.name for test in grading.tests])
        extra = [test.name for test in grading.tests if test.score and test.name not in ta]
        if extra:
            over[name] = extra
    if over:
        return f"the grader gives points a TA does not: {over}"
    alone = {name: {todo: earned(gradings[name], todo) for todo in BY_REGION} for name in ALONE}
    above = {name: (gradings[name].score, bound(alone, ROWS[name])) for name in MIXES
             if gradings[name].score > bound(alone, ROWS[name])[0]}
    return f"mixes earn more than their parts alone: {above}" if above else None


TABLE = graded_tables.GradedTable(
    block=BLOCK, command="python -m course.nonsense",
    modules=("course/docs/nonsense.py", "course/docs/one_slip.py"),
    submissions=row_submissions, table=table, refusal=refusal)


def main(argv: Sequence[str] | None = None) -> int:
    return graded_tables.main(TABLE, "Grade every nonsense row and print the tables (or write "
                              "them, with their inputs' digest, into course/README.md).", argv)


if __name__ == "__main__":
    sys.exit(main())
