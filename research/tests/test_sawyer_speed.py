"""sawyer_speed.py: the discrete Sawyer env's random-action step rate."""

import math

import pytest

pytest.importorskip("mujoco", reason="MuJoCo is needed for the Sawyer environment")

from research.sawyer_speed import measure_steps_per_second  # noqa: E402


def test_a_short_random_run_gives_a_finite_positive_rate():
    rate = measure_steps_per_second(num_steps=120, seed=0)
    assert math.isfinite(rate) and rate > 0
