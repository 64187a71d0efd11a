"""The one-slip table: what grading takes from a submission with one slip in one TODO region.

Each fill below is a student's code for one TODO region with one slip in it; the submission is
the reference everywhere else (its regions read from the markers, ``markers.fill_regions``). The
table of course/README.md, between the whole lines ``<!-- BEGIN GENERATED one-slip -->`` and
``<!-- END GENERATED one-slip -->``, gives each fill's failed tests and lost points; its first row
is the correct fills of all four regions, which must lose nothing.

    python -m course.one_slip            # grade every fill and print the table (minutes)
    python -m course.one_slip --write    # and write it, with its inputs' digest, into the README
    python -m course.one_slip --check    # grade every fill; exit 1 unless the README agrees

The block ends with the digest of what its grading read (``course/docs/graded_tables.py``): a
fast test (course/tests/test_one_slip.py) and ``course.release`` refuse while the grader, the
reference or these fills have changed since the table was graded.
"""

from __future__ import annotations

import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from course.build.markers import fill_regions
from course.docs import graded_tables
from course.grade import report
from course.grade.submission import STUDENT_FILES

REPO = Path(__file__).resolve().parents[2]
README = REPO / "course" / "README.md"
BLOCK = "one-slip"  # course/README.md's generated block

# The regions, named by their TODO line (a TODO line edited in trainer.py or run_episode.py is
# edited here too; fill_regions names the TODOs it knows when one is missing).
FINAL = "relabel for her_type 'final'"
FUTURE = "relabel for her_type 'future'"
RANDOM = "relabel for her_type 'random'"
STEP = "take one greedy step and record its transition"
SHORT = {FINAL: "final", FUTURE: "future", RANDOM: "random", STEP: "run_episode step"}

# A correct fill of each region, in a student's words rather than the reference's; each slip
# below changes one of them.
CORRECT = {
    FINAL: """\
final_goal = episode_experience[-1][3]
replay_buffer.add(
    np.concatenate([state, final_goal]),
    action,
    env_reward_function(next_state, final_goal),
    np.concatenate([next_state, final_goal]),
)
""",
    FUTURE: """\
for _ in range(num_relabeled):
    index = np.random.randint(t, num_steps)
    relabeled_goal = episode_experience[index][3]
    replay_buffer.add(
        np.concatenate([state, relabeled_goal]),
        action,
        env_reward_function(next_state, relabeled_goal),
        np.concatenate([next_state, relabeled_goal]),
    )
""",
    RANDOM: """\
for _ in range(num_relabeled):
    index = np.random.randint(0, num_steps)
    relabeled_goal = episode_experience[index][3]
    replay_buffer.add(
        np.concatenate([state, relabeled_goal]),
        action,
        env_reward_function(next_state, relabeled_goal),
        np.concatenate([next_state, relabeled_goal]),
    )
""",
    STEP: """\
with torch.no_grad():
    row = torch.as_tensor(np.concatenate([state, goal]), device=device).unsqueeze(0)
    action = int(q_net(row).argmax(dim=1).item())
observation, reward, terminated, truncated, info = env.step(action)
next_state = np.asarray(observation["observation"], dtype=np.float32)
episode_experience.append((state, action, float(reward), next_state, goal))
episodic_return += float(reward)
succeeded = succeeded or bool(info["successful_this_state"])
state = next_state
if terminated or truncated:
    break
""",
}


@dataclass(frozen=True)
class Fill:
    todo: str  # the region it fills
    slip: str  # what is wrong, for the table
    code: str


def slip(todo: str, what: str, *edits: tuple[str, str]) -> Fill:
    """The correct fill of ``todo`` with each (old, new) edit made; each old text occurs once."""
    code = CORRECT[todo]
    for old, new in edits:
        if code.count(old) != 1:
            raise ValueError(f"{what}: {old!r} is not in the correct fill exactly once")
        code = code.replace(old, new)
    return Fill(todo, what, code)


def _in_a_loop(code: str) -> str:
    return "for _ in range(num_relabeled):\n" + "".join(f"    {line}\n"
                                                        for line in code.splitlines())


_STEP_ACT = "    action = int(q_net(row).argmax(dim=1).item())\n"

FILLS: dict[str, Fill] = {
    # --- 'final' ---
    "final_uses_the_wrong_transition": slip(
        FINAL, "goal: the last transition's state, not the state it reached",
        ("episode_experience[-1][3]", "episode_experience[-1][0]")),
    "final_goal_is_the_start_state": slip(
        FINAL, "goal: the episode's first state",
        ("episode_experience[-1][3]", "episode_experience[0][0]")),
    "final_goal_one_step_early": slip(
        FINAL, "goal: the state reached one step before the end (index -2)",
        ("episode_experience[-1][3]", "episode_experience[-2][3]")),
    "reward_on_state": slip(
        FINAL, "reward for the state before the step: env_reward_function(state, ...)",
        ("env_reward_function(next_state,", "env_reward_function(state,")),
    "final_reward_not_recomputed": slip(
        FINAL, "reward not recomputed: the original reward is stored",
        ("env_reward_function(next_state, final_goal)", "reward")),
    "final_reward_for_the_original_goal": slip(
        FINAL, "reward recomputed for the original goal",
        ("env_reward_function(next_state, final_goal)", "env_reward_function(next_state, goal)")),
    "final_observation_keeps_the_old_goal": slip(
        FINAL, "the stored observation keeps the original goal",
        ("np.concatenate([state, final_goal])", "np.concatenate([state, goal])")),
    "several_copies_for_final": Fill(
        FINAL, "num_relabeled copies instead of one", _in_a_loop(CORRECT[FINAL])),
    "goal_relabeled_in_place": slip(
        FINAL, "the goal array is overwritten in place (goal[:] = ...), changing the episode",
        ("final_goal = episode_experience[-1][3]\n",
         "goal[:] = episode_experience[-1][3]\nfinal_goal = goal\n")),
    "relabeled_transition_written_back": Fill(
        FINAL, "stores the copy right, then writes it back into episode_experience",
        CORRECT[FINAL] + "episode_experience[t] = (state, action, env_reward_function(next_state, "
                         "final_goal), next_state, final_goal)\n"),
    "final_left_empty": Fill(FINAL, "not done: the region is `pass`", "pass\n"),
    # --- 'future' ---
    "future_from_t_plus_1": slip(
        FUTURE, "draws from t + 1 on: the transition itself is never its goal",
        ("np.random.randint(t, num_steps)",
         "np.random.randint(t + 1, num_steps) if t + 1 < num_steps else t")),
    "future_from_the_past": slip(
        FUTURE, "draws from the past, 0 ... t",
        ("np.random.randint(t, num_steps)", "np.random.randint(0, t + 1)")),
    "future_never_the_last_step": slip(
        FUTURE, "upper end one short: randint(t, num_steps - 1)",
        ("np.random.randint(t, num_steps)", "np.random.randint(t, num_steps - 1)")),
    "future_stdlib_randint_includes_the_end": slip(
        FUTURE, "random.randint(t, num_steps), whose upper end is included",
        ("np.random.randint(t, num_steps)", "random.randint(t, num_steps)")),
    "future_offset_forgotten": slip(
        FUTURE, "draws 0 ... T - t - 1, the offset t forgotten",
        ("np.random.randint(t, num_steps)", "np.random.randint(0, num_steps - t)")),
    "future_one_draw_for_all_copies": slip(
        FUTURE, "one draw shared by all num_relabeled copies",
        ("for _ in range(num_relabeled):\n    index = np.random.randint(t, num_steps)\n",
         "index = np.random.randint(t, num_steps)\nfor _ in range(num_relabeled):\n")),
    "future_one_copy": Fill(
        FUTURE, "one copy instead of num_relabeled",
        "".join(line[4:] + "\n" for line in CORRECT[FUTURE].splitlines()[1:])),
    "goal_taken_from_state": slip(
        FUTURE, "goal: the drawn transition's state, not the state it reached",
        ("episode_experience[index][3]", "episode_experience[index][0]")),
    "future_reward_not_recomputed": slip(
        FUTURE, "reward not recomputed: the original reward is stored",
        ("env_reward_function(next_state, relabeled_goal)", "reward")),
    "future_reward_on_state": slip(
        FUTURE, "reward for the state before the step: env_reward_function(state, ...)",
        ("env_reward_function(next_state,", "env_reward_function(state,")),
    "future_left_empty": Fill(FUTURE, "not done: the region is `pass`", "pass\n"),
    # --- 'random' ---
    "random_limited_to_the_future": slip(
        RANDOM, "draws from t on, as 'future' does",
        ("np.random.randint(0, num_steps)", "np.random.randint(t, num_steps)")),
    "random_never_the_last_step": slip(
        RANDOM, "upper end one short: randint(0, num_steps - 1)",
        ("np.random.randint(0, num_steps)", "np.random.randint(0, num_steps - 1)")),
    "random_stdlib_randint_includes_the_end": slip(
        RANDOM, "random.randint(0, num_steps), whose upper end is included",
        ("np.random.randint(0, num_steps)", "random.randint(0, num_steps)")),
    "random_one_draw_for_all_copies": slip(
        RANDOM, "one draw shared by all num_relabeled copies",
        ("for _ in range(num_relabeled):\n    index = np.random.randint(0, num_steps)\n",
         "index = np.random.randint(0, num_steps)\nfor _ in range(num_relabeled):\n")),
    "random_goal_from_state": slip(
        RANDOM, "goal: the drawn transition's state, not the state it reached",
        ("episode_experience[index][3]", "episode_experience[index][0]")),
    "random_reward_not_recomputed": slip(
        RANDOM, "reward not recomputed: the original reward is stored",
        ("env_reward_function(next_state, relabeled_goal)", "reward")),
    "random_left_empty": Fill(RANDOM, "not done: the region is `pass`", "pass\n"),
    # --- run_episode's step ---
    "gradient_tracking_on": slip(
        STEP, "q_net called with gradient tracking on (no torch.no_grad())",
        ("with torch.no_grad():\n    row", "row"), (_STEP_ACT, _STEP_ACT[4:])),
    "float64_observation_kept": slip(
        STEP, "the network's input is made float32, the stored arrays are not",
        ("device=device)", "dtype=torch.float32, device=device)"),
        ('np.asarray(observation["observation"], dtype=np.float32)',
         'observation["observation"]')),
    "numpy_bool_succeeded": slip(
        STEP, "succeeded is a NumPy bool: np.logical_or(...)",
        ('succeeded or bool(info["successful_this_state"])',
         'np.logical_or(succeeded, info["successful_this_state"])')),
    "success_only_at_the_last_step": slip(
        STEP, "succeeded is the last step's success only",
        ('succeeded or bool(info["successful_this_state"])',
         'bool(info["successful_this_state"])')),
    "epsilon_greedy_action": slip(
        STEP, "explores: a random action 20% of the time",
        (_STEP_ACT, _STEP_ACT + "if np.random.rand() < 0.2:\n"
                                "    action = int(env.action_space.sample())\n")),
    "greedy_takes_the_argmin": slip(
        STEP, "argmin instead of argmax", ("argmax(dim=1)", "argmin(dim=1)")),
    "action_not_an_int": slip(
        STEP, "the action is a tensor: argmax(dim=1)[0], no int(...)",
        ("int(q_net(row).argmax(dim=1).item())", "q_net(row).argmax(dim=1)[0]")),
    "unbatched_network_input": slip(
        STEP, "q_net gets one vector, not a batch of one row",
        (".unsqueeze(0)", ""), ("argmax(dim=1)", "argmax(dim=0)")),
    "ignores_truncated": slip(
        STEP, "stops only when terminated",
        ("if terminated or truncated:", "if terminated:")),
    "ignores_terminated": slip(
        STEP, "stops only when truncated",
        ("if terminated or truncated:", "if truncated:")),
    "state_updated_in_place": slip(
        STEP, "state[:] = next_state: every transition holds the same array",
        ("state = next_state\n", "state[:] = next_state\n")),
    "state_not_advanced": slip(
        STEP, "state is never advanced to next_state", ("state = next_state\n", "")),
    "next_state_recorded_as_state": slip(
        STEP, "the transition stores state as its next_state",
        ("float(reward), next_state, goal)", "float(reward), state, goal)")),
    "return_is_the_last_reward": slip(
        STEP, "episodic_return = the last reward, not the sum",
        ("episodic_return += float(reward)", "episodic_return = float(reward)")),
    "last_transition_dropped": slip(
        STEP, "leaves the loop before recording the step that ends the episode",
        ("episode_experience.append(", "if terminated or truncated:\n    break\n"
                                       "episode_experience.append(")),
}
CORRECT_ROW = "all_correct"  # the correct fills of every region together: nothing lost


def submission(fills: Mapping[str, str], root: Path = REPO) -> dict[str, str]:
    """The student files of a submission: ``fills`` (TODO -> code), the reference elsewhere."""
    return fill_regions({name: (root / name).read_text(encoding="utf-8")
                         for name in STUDENT_FILES}, fills)


def fill_submissions() -> dict[str, dict[str, str]]:
    """Every row's submission: the correct fills first, then one per fill."""
    return {CORRECT_ROW: submission(CORRECT),
            **{name: submission({fill.todo: fill.code}) for name, fill in FILLS.items()}}


def lost(grading: report.Grading) -> tuple[list[str], float]:
    """The tests a grading failed (skipped ones count for nothing) and the points they lost."""
    failed = [test for test in grading.tests if test.status == "failed"]
    return [test.name for test in failed], sum(test.max_score - test.score for test in failed)


def table(gradings: Mapping[str, report.Grading]) -> str:
    """The Markdown table: one row per graded submission, in the order given."""
    rows = ["| fill | TODO | the slip | tests failed | points lost |", "|---|---|---|---|---|"]
    for name, grading in gradings.items():
        failed, points = lost(grading)
        if name == CORRECT_ROW:
            where, what = "all four", "none: the correct fills of every region"
        else:
            where, what = SHORT[FILLS[name].todo], FILLS[name].slip
        tests = ", ".join(f"`{test}`" for test in failed) or "none"
        rows.append(f"| `{name}` | {where} | {what} | {tests} | {points:g} |")
    return "\n".join(rows)


TABLE = graded_tables.GradedTable(
    block=BLOCK, command="python -m course.one_slip", modules=("course/docs/one_slip.py",),
    submissions=fill_submissions, table=table)


def main(argv: Sequence[str] | None = None) -> int:
    return graded_tables.main(TABLE, "Grade every one-slip fill and print the table (or write "
                              "it, with its inputs' digest, into course/README.md).", argv)


if __name__ == "__main__":
    sys.exit(main())
