"""Graded test of the whole loop: ``train`` with the student's two functions learns bit flipping.

HER final on 6 bits reaches full success well within 100 epochs with the reference (the public
test ``test_six_bits_with_final_reaches_full_success_within_100_epochs`` asks the same). Final
relabeling draws no random numbers, so a correct solution learns exactly as the reference does.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from course.graded_tests import CheckFailed, GradedTest, Group, Probe

TIME_LIMIT_S = 180.0
NUM_EPOCHS = 100


def check_learns(data: dict[str, Any]) -> str:
    success = data["train/six_bits_final"]["success_rates"]
    if len(success) != NUM_EPOCHS or not all(np.isfinite(success)):
        raise CheckFailed(f"train returned {len(success)} epochs of statistics, expected "
                          f"{NUM_EPOCHS}")
    last = float(np.mean(success[-10:]))
    if max(success) < 1.0 or last < 0.9:
        raise CheckFailed(f"6 bits, her_type 'final', {NUM_EPOCHS} epochs: best success rate "
                          f"{max(success):.2f}, mean of the last 10 epochs {last:.2f}; a correct "
                          "solution reaches 1.0 and stays above 0.9")
    return f"best success rate {max(success):.2f}, last 10 epochs {last:.2f}"


def build() -> tuple[list[Group], list[GradedTest]]:
    probe = Probe("train/six_bits_final", "train",
                  {"num_bits": 6, "num_epochs": NUM_EPOCHS, "her_type": "final", "seed": 42})
    group = Group("train", (probe,), TIME_LIMIT_S)
    test = GradedTest("train.six_bits_final", f"train with HER final learns 6-bit flipping "
                      f"within {NUM_EPOCHS} epochs", group.name, (probe.id,), check_learns)
    return [group], [test]
