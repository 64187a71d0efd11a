"""fit_optimal_q.py: exact optimal Q-values, the regression data, a fit that solves small n."""

import itertools
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from research.fit_optimal_q import (
    fit_optimal_q,
    greedy_success_rate,
    optimal_q_values,
    random_states_and_goals,
    regression_batch,
)
from research.q_networks import Q_NETWORKS

pytestmark = pytest.mark.slow  # trains networks: seconds each

REPO = Path(__file__).resolve().parents[2]


def value_iteration_q(num_bits: int, goal: tuple[int, ...], gamma: float) -> dict:
    """Q*(s, a) for one goal by value iteration over all 2^n states: reward 0 on the step that
    reaches the goal, -1 otherwise, and the episode ends at the goal."""
    states = list(itertools.product([0, 1], repeat=num_bits))
    value = dict.fromkeys(states, 0.0)

    def q(state, action):
        next_state = list(state)
        next_state[action] = 1 - next_state[action]
        next_state = tuple(next_state)
        return 0.0 if next_state == goal else -1.0 + gamma * value[next_state]

    for _ in range(200):
        value = {s: 0.0 if s == goal else max(q(s, a) for a in range(num_bits)) for s in states}
    return {(s, a): q(s, a) for s in states for a in range(num_bits)}


@pytest.mark.parametrize("gamma", [0.98, 0.5, 1.0])
def test_the_closed_form_matches_value_iteration(gamma):
    num_bits, goal = 4, (1, 0, 1, 1)
    for (state, action), expected in value_iteration_q(num_bits, goal, gamma).items():
        distance = sum(s != g for s, g in zip(state, goal, strict=True))
        distance_after = distance - 1 if state[action] != goal[action] else distance + 1
        got = optimal_q_values(torch.tensor(distance_after), gamma).item()
        assert got == pytest.approx(expected, abs=1e-5), (state, action)


def test_goals_differ_from_their_state_in_exactly_the_asked_number_of_bits():
    generator = torch.Generator().manual_seed(0)
    distances = torch.tensor([1, 3, 7, 10, 10])
    states, goals = random_states_and_goals(10, distances, generator)
    assert torch.equal((states != goals).sum(dim=1), distances)
    assert set(states.unique().tolist()) <= {0.0, 1.0}


def test_the_flipped_bits_are_spread_uniformly():
    generator = torch.Generator().manual_seed(0)
    states, goals = random_states_and_goals(8, torch.full((4000,), 2), generator)
    flip_frequency = (states != goals).float().mean(dim=0).numpy()
    np.testing.assert_allclose(flip_frequency, 2 / 8, atol=0.03)


def test_each_target_is_the_optimal_value_of_its_row_and_action():
    generator = torch.Generator().manual_seed(1)
    inputs, actions, targets = regression_batch(6, 256, 6, 0.9, generator)
    assert inputs.shape == (256, 12) and actions.dtype == torch.int64
    states, goals = inputs[:, :6], inputs[:, 6:]
    for state, goal, action, target in zip(states, goals, actions, targets, strict=True):
        after = state.clone()
        after[action] = 1 - after[action]
        distance_after = int((after != goal).sum())
        assert target.item() == pytest.approx(-(1 - 0.9**distance_after) / (1 - 0.9))


def test_training_goals_stay_within_max_distance():
    generator = torch.Generator().manual_seed(2)
    inputs, _, _ = regression_batch(20, 1000, 3, 0.98, generator)
    distances = (inputs[:, :20] != inputs[:, 20:]).sum(dim=1)
    assert set(distances.tolist()) == {1, 2, 3}


class PerfectQNetwork(nn.Module):
    def forward(self, state_and_goal):
        state, goal = state_and_goal.chunk(2, dim=1)
        return (state != goal).float()


def test_the_optimal_policy_succeeds_from_every_distance():
    generator = torch.Generator().manual_seed(0)
    for distance in (1, 5, 12):
        assert greedy_success_rate(PerfectQNetwork(), 12, distance, 50, generator) == 1.0


def test_a_policy_that_flips_the_wrong_bits_never_succeeds():
    class FlipMatchingBit(nn.Module):
        def forward(self, state_and_goal):
            state, goal = state_and_goal.chunk(2, dim=1)
            return (state == goal).float()

    generator = torch.Generator().manual_seed(0)
    assert greedy_success_rate(FlipMatchingBit(), 8, 2, 50, generator) == 0.0


def test_regression_teaches_the_network_to_solve_six_bits():
    progress = list(fit_optimal_q(6, steps=1500, eval_every=500, distances=[1, 3, 6]))
    assert [row.step for row in progress] == [500, 1000, 1500]
    assert progress[-1].success_rates == {1: 1.0, 3: 1.0, 6: 1.0}
    assert progress[-1].loss < progress[0].loss


def test_the_same_seed_gives_the_same_fit():
    def run():
        rows = fit_optimal_q(8, steps=200, eval_every=100, distances=[2], seed=3)
        return [(row.loss, row.success_rates) for row in rows]

    assert run() == run()


def run_script(*args):
    return subprocess.run([sys.executable, "-m", "research.fit_optimal_q", *args], cwd=REPO,
                          capture_output=True, text=True, timeout=120)


def test_the_script_prints_one_table_row_per_evaluation():
    result = run_script("--num_bits", "4", "--steps", "60", "--eval_every", "20",
                        "--episodes", "10")
    assert result.returncode == 0, result.stderr
    rows = [line for line in result.stdout.splitlines() if line.startswith("| ")]
    assert rows[0] == "| step | loss | 1 bit | 2 bits | seconds |"
    assert [row.split(" | ")[0] for row in rows[1:]] == ["| 20", "| 40", "| 60"]


@pytest.mark.parametrize("args, message", [
    (["--num_bits", "1"], "--num_bits: must be >= 2, got 1"),
    (["--num_bits", "8", "--max_distance", "9"], "--max_distance must be at most --num_bits"),
    (["--num_bits", "8", "--distances", "2", "10"], "--distances must be at most --num_bits"),
    (["--lr", "0"], "--lr: must be in (0, inf), got 0"),
])
def test_bad_arguments_give_a_one_line_error(args, message):
    result = run_script(*args)
    assert result.returncode == 2
    assert result.stdout == ""
    assert len(result.stderr.splitlines()) == 1 and message in result.stderr


# Without a summary of the other bits a bitwise network cannot tell near goals from far ones,
# and its regression optimum need not rank a differing bit first (at 6 bits it does not hold
# that ranking: 1.0 at step 1,500, 0.05 at 2,000). It learns from DQN+HER instead, tested in
# test_network_study.py.
@pytest.mark.parametrize("kind", [kind for kind in Q_NETWORKS if kind != "bitwise_no_summary"])
def test_every_network_with_a_summary_learns_six_bits_from_the_optimal_values(kind):
    progress = list(fit_optimal_q(6, steps=3000, eval_every=1000, distances=[1, 3, 6],
                                  hidden_dim=64, q_network=kind))
    assert progress[-1].success_rates == {1: 1.0, 3: 1.0, 6: 1.0}


def test_the_script_fits_the_network_it_is_asked_for():
    result = run_script("--num_bits", "4", "--steps", "20", "--q_network", "bitwise_pooled",
                        "--episodes", "5")
    assert result.returncode == 0, result.stderr
    assert "bitwise_pooled network" in result.stdout.splitlines()[0]
