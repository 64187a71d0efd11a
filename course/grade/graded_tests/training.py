"""Graded test of the whole loop: the handout's ``train`` with the student's two functions learns
bit flipping, judged on a network that the grading process trains itself from verified records.

The child runs the handout's own ``train`` (built from the starter, not the submitted file's; see
``probe.probe_train``) with the submission's ``update_replay_buffer`` and ``run_episode``, and
records every episode run_episode returns and every ``replay_buffer.add`` update_replay_buffer
makes. Nothing of the child's network is graded. Here the given ``train`` of the grader's own
``trainer.py`` runs again on the grader's own ``BitFlipEnv``, with the same arguments, fed the
records (``replay.replay_training``): each episode is checked against the env (same start and
goal, greedy actions of this network, the env's rewards and next states, stopping when the
episode ends), each add checked to be a transition of the episode just returned or a copy of one
relabeled with a state of that episode, and the updates replayed from those adds. For honest code
the two runs are bit-identical. That network's greedy policy is then run on the grader's env,
with seeds the child never used, for ``EVAL_EPISODES`` episodes. The success rates that the child
reports from training are only shown beside it.

HER final on 6 bits reaches full success well within 100 epochs with the reference (the public
test ``test_six_bits_with_final_reaches_full_success_within_100_epochs`` asks the same); final
relabeling draws no random numbers, so a correct solution learns exactly as the reference does.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from course.grade.graded_tests.base import CheckFailed, GradedTest, Group, Probe
from course.grade.graded_tests.replay import replay_training

REFERENCE_ROOT = Path(__file__).resolve().parents[3]


def _given_defaults() -> Any:
    """``config.DEFAULTS`` of the grader's own root: the settings of the handout's train."""
    if str(REFERENCE_ROOT) not in sys.path:
        sys.path.insert(0, str(REFERENCE_ROOT))
    from config import DEFAULTS

    return DEFAULTS


TIME_LIMIT_S = 180.0
NUM_EPOCHS = 100
NUM_BITS = 6
NUM_EPISODES = _given_defaults().num_episodes  # episodes per epoch: the given train's default
HER_TYPE = "final"
# The grader's own choice, not main.py's default: the seed the public twin trains with and at
# which the reference was checked; of training, in the child and in the grader's replay alike.
SEED = 42
# Records kept of the child's training: every episode train asks for, and 4 times the adds of a
# correct 'final' relabeling (an original and a copy of each of at most NUM_BITS steps).
MAX_EPISODES = NUM_EPOCHS * NUM_EPISODES
MAX_ADDS = 4 * 2 * NUM_BITS * MAX_EPISODES
MAX_VALUES = 2 * NUM_BITS  # numbers of the longest value an honest record holds: an observation
EVAL_EPISODES = 1000  # the standard error of a rate near 0.95 is then under 0.01
EVAL_SEED = 20_251_216  # not the training seed (42): start states and goals the child never drew
PASS_RATE = 0.9  # the reference's greedy policy succeeds in every episode; chance is far below
# The public test that mirrors the graded one (see GradedTest.public_twins).
PUBLIC_TWINS: dict[str, tuple[str, ...]] = {
    "train.six_bits_final":
        ("tests/test_training.py::test_six_bits_with_final_reaches_full_success_within_100_epochs",),
}


def _bit_flip_env(num_bits: int) -> Any:
    """The grader's own ``BitFlipEnv`` (its files, not the workspace the student's code ran in)."""
    if str(REFERENCE_ROOT) not in sys.path:
        sys.path.insert(0, str(REFERENCE_ROOT))
    from bit_flip_env import BitFlipEnv

    return BitFlipEnv(num_bits=num_bits)


def greedy_success_rate(weights: dict[str, np.ndarray], num_bits: int, episodes: int,
                        seed: int) -> float:
    """Fraction of ``episodes`` fresh episodes that the network's greedy policy solves."""
    env = _bit_flip_env(num_bits)
    observation, _ = env.reset(seed=seed)
    solved = 0
    for _ in range(episodes):
        for _ in range(num_bits):
            x = np.concatenate([observation["observation"], observation["desired_goal"]])
            hidden = np.maximum(weights["hidden.weight"] @ x + weights["hidden.bias"], 0.0)
            q = weights["output.weight"] @ hidden + weights["output.bias"]
            observation, _, terminated, truncated, info = env.step(int(np.argmax(q)))
            if info["successful_this_state"]:
                solved += 1
            if terminated or truncated:
                break
        observation, _ = env.reset()
    return solved / episodes


def trained_weights(record: dict[str, Any]) -> dict[str, np.ndarray]:
    """The arrays of the network the grader trains from the child's checked records."""
    q_net = replay_training(record, REFERENCE_ROOT, num_bits=NUM_BITS, num_epochs=NUM_EPOCHS,
                            her_type=HER_TYPE, seed=SEED, num_episodes=NUM_EPISODES)
    return {name: tensor.detach().cpu().numpy().astype(np.float64)
            for name, tensor in q_net.state_dict().items()}


def check_learns(data: dict[str, Any]) -> str:
    record = data["train/six_bits_final"]
    weights = trained_weights(record)
    rate = greedy_success_rate(weights, NUM_BITS, EVAL_EPISODES, EVAL_SEED)
    reported = record.get("success_rates")
    context = ""
    if isinstance(reported, list) and reported and all(
            isinstance(x, int | float) and math.isfinite(x) for x in reported):
        context = (f" (while training, your code's process reported a best success rate of "
                   f"{max(reported):.2f} over {len(reported)} epochs; that is not graded)")
    if rate < PASS_RATE:
        raise CheckFailed(f"6 bits, her_type 'final', {NUM_EPOCHS} epochs of the handout's train: "
                          f"the trained network's greedy policy solved {rate:.3f} of "
                          f"{EVAL_EPISODES} new episodes; a correct solution solves at least "
                          f"{PASS_RATE}{context}")
    return f"the trained network solved {rate:.3f} of {EVAL_EPISODES} new episodes{context}"


def build() -> tuple[list[Group], list[GradedTest]]:
    probe = Probe("train/six_bits_final", "train",
                  {"num_bits": NUM_BITS, "num_epochs": NUM_EPOCHS, "her_type": HER_TYPE,
                   "num_episodes": NUM_EPISODES, "seed": SEED, "max_episodes": MAX_EPISODES,
                   "max_adds": MAX_ADDS, "max_values": MAX_VALUES})
    group = Group("train", (probe,), TIME_LIMIT_S)
    test = GradedTest("train.six_bits_final", f"the handout's train with your relabeling and "
                      f"run_episode learns 6-bit flipping with HER final in {NUM_EPOCHS} epochs "
                      "(the grader evaluates the trained network)", group.name, (probe.id,),
                      check_learns)
    return [group], [test]
